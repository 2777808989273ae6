"""Data augmentation of training examples.

Rotation (as in Transporter Networks): turning an orthographic view's image about its centre is what a view turned about its own axis
would see, so a handful of demonstrations teach the networks parts at every yaw. The pick view,
its negatives and the place views of one example turn by the same angle: the crop taken around
the turned pick pixel then turns with the place, and the place's rotation bin stays right.

Place turn: pick and place are seen in views of their own, so turning the place views alone by
``k`` rotation bins is what a goal turned by ``k`` bins about the place view's axis would look like
(orthographic views: the image turns, nothing else changes); the place pixel turns with the views
and the demonstrated rotation becomes ``bin + k``. The shared turn above never changes the
relative rotation, so ten demonstrations teach ten rotation bins; with the place turn every
demonstration teaches all of them, and the Transport has to match the part's shape to the goal's.

Pick offset: the Transport is asked with a pick pixel ``delta`` away from the demonstrated one, and
the place label moves to where the tool would have to go to put the part in the same place when
held there. The part is rigid in the cup, so the tool's offset turns with the part:
``place' = place + R(theta) delta`` (``theta`` the place rotation, image u toward v). A pick that
lands on another spot of the part (the other end of an L block) is then still placed right.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F


def rotate_pixel(u: float, v: float, angle_rad: float, width: int, height: int) -> tuple[float, float]:
    """Where pixel (u, v) lands when the image turns by ``angle_rad`` about its centre (image axes)."""
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    du, dv = u - cx, v - cy
    return cx + c * du - s * dv, cy + s * du + c * dv


ROTATION_FILLS = ("zeros", "reflection")


def check_rotation_fill(fill: str) -> str:
    if fill not in ROTATION_FILLS:
        raise ValueError(f"rotation fill must be one of {ROTATION_FILLS}, not {fill!r}")
    return fill


def rotate_images(x: torch.Tensor, angle_rad: float, fill: str = "zeros") -> torch.Tensor:
    """(N, C, H, W) images turned by ``angle_rad`` about their centre, as ``rotate_pixel`` moves pixels.

    ``fill`` is what the pixels turned in from outside read: "zeros" (a flat mid-grey table) or
    "reflection" (the image mirrored at its border). With zeros, the image corners of nearly every
    training view read the flat fill, so a network never learns what to score at the corners of a
    real view, where it meets real content next to its own padding; mirrored content is
    real-looking there.
    """
    check_rotation_fill(fill)
    n, _, h, w = x.shape
    # output pixel p -> input pixel R(-a) (p - c) + c, in align_corners=True normalised coordinates
    sx, sy = (w - 1) / 2.0, (h - 1) / 2.0
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    theta = torch.tensor([[c, s * sy / sx, 0.0], [-s * sx / sy, c, 0.0]], dtype=x.dtype, device=x.device)
    grid = F.affine_grid(theta.expand(n, 2, 3), list(x.shape), align_corners=True)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode=fill, align_corners=True)


def draw_rotation(
    rng: np.random.Generator, pixels: list[tuple[int, int]], width: int, height: int, margin_px: int = 4, tries: int = 8
) -> float:
    """A uniform angle that keeps every label pixel ``margin_px`` inside the image (0 if none found)."""
    for _ in range(tries):
        angle = float(rng.uniform(-math.pi, math.pi))
        if all(
            margin_px <= pu < width - margin_px and margin_px <= pv < height - margin_px
            for pu, pv in (rotate_pixel(u, v, angle, width, height) for u, v in pixels)
        ):
            return angle
    return 0.0


def draw_place_turn(
    rng: np.random.Generator,
    place_uv: tuple[float, float],
    width: int,
    height: int,
    n_rotations: int,
    margin_px: int = 4,
    tries: int = 8,
) -> int:
    """A uniform number of rotation bins to turn the place views by, keeping the place pixel
    ``margin_px`` inside the image (0 if none found)."""
    for _ in range(tries):
        k = int(rng.integers(n_rotations))
        u, v = rotate_pixel(*place_uv, 2.0 * math.pi * k / n_rotations, width, height)
        if margin_px <= u < width - margin_px and margin_px <= v < height - margin_px:
            return k
    return 0


def offset_place_pixel(
    place_uv: tuple[float, float], pick_offset_uv: tuple[float, float], angle_rad: float
) -> tuple[float, float]:
    """The place pixel for a pick moved by ``pick_offset_uv`` on a part that turns by ``angle_rad``."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    du, dv = pick_offset_uv
    return place_uv[0] + c * du - s * dv, place_uv[1] + s * du + c * dv


def draw_pick_offset(rng: np.random.Generator, radius_px: float) -> tuple[float, float]:
    """A pick offset drawn uniformly from the disc of ``radius_px``."""
    r = radius_px * math.sqrt(float(rng.uniform()))
    a = float(rng.uniform(-math.pi, math.pi))
    return r * math.cos(a), r * math.sin(a)
