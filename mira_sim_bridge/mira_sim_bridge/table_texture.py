"""A deterministic mat texture for the cell's table, so that its surface has something to match.

A uniform table gives multi-view stereo (and a radiance field) nothing to lock onto: its depth
is unconstrained by the images. A real kitting table has a mat or wood grain; this one gets a
warm-grey mottled mat: smooth noise at several scales (features from ~1 cm to ~10 cm on the
1.3 m table) plus darker and lighter flecks. Colours stay close to neutral and mid-dark, away
from every task colour (objects.COLOURS: saturated parts, white/pink/yellow distractors, the
light wood stands, the blue-grey fixture) and far from pure red/green/blue (the calibration
markers are segmented by channel ratio). The image is generated from a fixed seed, written once
to a cache file (objects.texture_file) and identical in every process.
"""

from __future__ import annotations

import cv2
import numpy as np

from mira_sim_bridge.objects import create_textured_box

TEXTURE_SIZE_PX = 1024  # ~1.3 mm per texel on the 1.3 m x 1.4 m table
TEXTURE_SEED = 2024
# Mean colour (RGB, 0..1) and the spread of the mottling around it; blue is damped a little (warm grey).
BASE_RGB = np.array([0.44, 0.42, 0.38])
CONTRAST = np.array([0.32, 0.31, 0.28])
# (noise grid cells across the texture, weight): blotches of ~8 cm down to grain of ~6 mm.
OCTAVES = ((16, 0.3), (40, 0.3), (100, 0.25), (220, 0.15))
FLECKS = 6000  # small discs, half darker and half lighter
FLECK_RADIUS_PX = (2, 6)  # 3-8 mm across


def table_texture_image(size_px: int = TEXTURE_SIZE_PX, seed: int = TEXTURE_SEED) -> np.ndarray:
    """(size, size, 3) uint8 RGB mat pattern, a pure function of its arguments."""
    rng = np.random.default_rng(seed)
    v = np.zeros((size_px, size_px), np.float64)
    for cells, weight in OCTAVES:
        grid = rng.uniform(-1.0, 1.0, (cells, cells))
        v += weight * cv2.resize(grid, (size_px, size_px), interpolation=cv2.INTER_CUBIC)
    v /= np.abs(v).max()
    flecks = np.zeros_like(v)
    for x, y, r, s in zip(
        rng.integers(0, size_px, FLECKS),
        rng.integers(0, size_px, FLECKS),
        rng.integers(FLECK_RADIUS_PX[0], FLECK_RADIUS_PX[1] + 1, FLECKS),
        rng.choice((-1.0, 1.0), FLECKS),
    ):
        cv2.circle(flecks, (int(x), int(y)), int(r), float(s), thickness=-1)
    v = np.clip(0.75 * v + 0.6 * flecks, -1.0, 1.0)
    rgb = BASE_RGB + 0.5 * CONTRAST * v[..., None]
    return np.round(np.clip(rgb, 0.0, 1.0) * 255.0).astype(np.uint8)


def create_table(
    client_id: int,
    lo_m: tuple[float, float, float],
    hi_m: tuple[float, float, float],
    lateral_friction: float = 1.0,
) -> int:
    """A fixed box body from ``lo_m`` to ``hi_m`` (base_link) showing the mat texture. Collision
    and contact parameters are those objects.create_compound gives a fixed box."""
    # Upside down, so that the table looks as the shipped checkpoints' demonstrations saw it.
    texture = table_texture_image()[::-1]
    return create_textured_box(client_id, lo_m, hi_m, texture, "mira_table_texture", lateral_friction)
