"""Procedurally drawn demonstrations for tests and benchmarks: labels follow from what is drawn.

In every view an arrow-shaped part (red, yellow tip) lies at the pick pixel and a goal outline of the
same shape (green, white tip) at the place pixel, turned by the demonstrated rotation. Only the view
aligned with the tool shows each at full length; the others show it foreshortened, so picking the
right view needs the image, as with real tilted renderings. A blue decoy of the part is added.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mira_common.views import OrthographicView, view_grid
from mira_policy.dataset import Demonstration, PixelLabel
from mira_policy.models.transport import rotation_angle_rad

_RED, _BLUE, _GREEN = (1.0, 0.1, 0.1), (0.1, 0.2, 1.0), (0.1, 0.9, 0.2)
_YELLOW, _WHITE = (1.0, 1.0, 0.0), (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class SyntheticConfig:
    grid_k: int = 2  # views = grid_k ** 2
    height: int = 32
    width: int = 64
    pixel_size_m: float = 0.0156
    n_rotations: int = 8
    half_length_px: float = 5.0
    half_width_px: float = 1.5
    foreshortening: float = 0.45  # length factor in views that are not aligned
    margin_px: int = 8


def _draw_arrow(rgb, depth, center_uv, angle, half_length, half_width, body, tip, height_m) -> None:
    h, w = depth.shape
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
    du, dv = uu - center_uv[0], vv - center_uv[1]
    along = du * math.cos(angle) + dv * math.sin(angle)
    across = -du * math.sin(angle) + dv * math.cos(angle)
    bar = (np.abs(along) <= half_length) & (np.abs(across) <= half_width)
    tip_mask = (along - half_length) ** 2 + across**2 <= (half_width + 1.0) ** 2
    rgb[bar] = body
    rgb[tip_mask] = tip
    depth[bar | tip_mask] -= height_m


def synthetic_views(config: SyntheticConfig = SyntheticConfig()) -> list[OrthographicView]:
    return view_grid(k=config.grid_k, width=config.width, height=config.height, pixel_size_m=config.pixel_size_m)


def synthetic_demonstration(
    rng: np.random.Generator,
    config: SyntheticConfig = SyntheticConfig(),
    pick_view: int | None = None,
    place_view: int | None = None,
    rotation_bin: int | None = None,
) -> Demonstration:
    """One scene drawn in ``grid_k ** 2`` views; unset view indices and rotation bin are drawn from ``rng``."""
    views = synthetic_views(config)
    n_views, h, w = len(views), config.height, config.width
    m = config.margin_px
    while True:  # three non-overlapping spots
        spots = np.stack([rng.integers(m, w - m, 3), rng.integers(m, h - m, 3)], axis=1)
        gaps = [np.abs(spots[i] - spots[j]).max() for i in range(3) for j in range(i + 1, 3)]
        if min(gaps) > 2 * config.half_length_px + 3:
            break
    pick_view = int(rng.integers(n_views)) if pick_view is None else pick_view
    place_view = int(rng.integers(n_views)) if place_view is None else place_view
    rotation_bin = int(rng.integers(config.n_rotations)) if rotation_bin is None else rotation_bin
    part_angle = float(rng.uniform(0.0, 2.0 * math.pi))
    goal_angle = part_angle + rotation_angle_rad(rotation_bin, config.n_rotations)
    decoy_angle = float(rng.uniform(0.0, 2.0 * math.pi))
    rgb = np.empty((n_views, h, w, 3), dtype=np.float32)
    depth = np.empty((n_views, h, w), dtype=np.float32)
    for i, view in enumerate(views):
        rgb[i] = 0.6 + 0.05 * rng.standard_normal((h, w, 1)).astype(np.float32)
        depth[i] = view.point_to_pixel(np.array([0.5, 0.0, 0.0]))[2]
        part_len = config.half_length_px * (1.0 if i == pick_view else config.foreshortening)
        goal_len = config.half_length_px * (1.0 if i == place_view else config.foreshortening)
        hw = config.half_width_px
        _draw_arrow(rgb[i], depth[i], spots[0], part_angle, part_len, hw, _RED, _YELLOW, 0.02)
        _draw_arrow(rgb[i], depth[i], spots[1], goal_angle, goal_len, hw, _GREEN, _WHITE, 0.0)
        _draw_arrow(rgb[i], depth[i], spots[2], decoy_angle, config.half_length_px, hw, _BLUE, _YELLOW, 0.02)
    return Demonstration(
        rgb=np.clip(rgb, 0.0, 1.0),
        depth_m=depth,
        views=views,
        pick=PixelLabel(pick_view, int(spots[0][0]), int(spots[0][1])),
        place=PixelLabel(place_view, int(spots[1][0]), int(spots[1][1]), rotation_bin),
    )
