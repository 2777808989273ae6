"""In-plane rotation of a training example's views, the data augmentation of Transporter Networks.

Turning an orthographic view's image about its centre is what a view turned about its own axis
would see, so a handful of demonstrations teach the networks parts at every yaw. The pick view,
its negatives and the place views of one example turn by the same angle: the crop taken around
the turned pick pixel then turns with the place, and the place's rotation bin stays right.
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


def rotate_images(x: torch.Tensor, angle_rad: float) -> torch.Tensor:
    """(N, C, H, W) images turned by ``angle_rad`` about their centre, as ``rotate_pixel`` moves pixels.
    Pixels turned in from outside read zero (mid-grey, table-level depth)."""
    n, _, h, w = x.shape
    # output pixel p -> input pixel R(-a) (p - c) + c, in align_corners=True normalised coordinates
    sx, sy = (w - 1) / 2.0, (h - 1) / 2.0
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    theta = torch.tensor([[c, s * sy / sx, 0.0], [-s * sx / sy, c, 0.0]], dtype=x.dtype, device=x.device)
    grid = F.affine_grid(theta.expand(n, 2, 3), list(x.shape), align_corners=True)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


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
