"""Uniform samples along rays, restricted to the box and to occupied cells.

Samples sit on a regular metric step along each (unit) ray from its box entry. Those kept lie
in a padded (R, K) layout, each row's at its front in their order along the ray, with a mask:
compositing is then a cumulative sum along dim 1, and the field is evaluated only at the M
masked samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mira_perception.nerf.occupancy import OccupancyGrid
from mira_perception.nerf.rays import Box, RayBundle, intersect_box


@dataclass
class RaySamples:
    s: torch.Tensor  # (R, K) metric distance of each sample from the ray origin along the unit direction
    # (R, K) bool, a prefix of each row: samples inside the box, before the exit, in an occupied cell
    mask: torch.Tensor
    points: torch.Tensor  # (M, 3) positions of the masked samples
    step_m: float
    unit_directions: torch.Tensor  # (R, 3)
    direction_norm: torch.Tensor  # (R,) |d|: depth t = s / |d|


def sample_rays(
    rays: RayBundle,
    box: Box,
    occupancy: OccupancyGrid | None,
    step_m: float,
    jitter: bool = False,
    generator: torch.Generator | None = None,
) -> RaySamples:
    norm = rays.directions.norm(dim=1)
    if not torch.all(norm > 0):
        raise ValueError("ray directions must be non-zero")
    unit = rays.directions / norm[:, None]
    if occupancy is not None:
        box = occupancy.bounds
        if box is None:  # nothing occupied: every ray is empty
            r = len(rays)
            z = torch.zeros(r, 1, device=rays.origins.device)
            return RaySamples(z, z.bool(), rays.origins[:0], step_m, unit, norm)
    t_enter, t_exit = intersect_box(rays, box)
    s_enter, s_exit = t_enter * norm, t_exit * norm
    length = (s_exit - s_enter).clamp(min=0.0)
    k = int(torch.ceil(length.max() / step_m).item()) if len(rays) else 0
    k = max(k, 1)
    offset = torch.full((len(rays), 1), 0.5, device=rays.origins.device)
    if jitter:
        offset = torch.rand(len(rays), 1, device=rays.origins.device, generator=generator)
    s = s_enter[:, None] + (torch.arange(k, device=rays.origins.device)[None, :] + offset) * step_m
    mask = s < s_exit[:, None]  # inside the box (and the occupied cells' bounds)
    if occupancy is not None:
        mask &= occupancy.query_along_rays(rays.origins, unit, s)
    ray_of = mask.nonzero()[:, 0]
    s_kept = s[mask]
    points = torch.addcmul(rays.origins[ray_of], s_kept[:, None], unit[ray_of])
    # Each ray's kept samples move to the front of its row, in order: empty samples add no
    # optical depth, so compositing is unchanged, and the layout shrinks to the longest row kept.
    counts = mask.sum(dim=1)
    width = max(int(counts.max()), 1) if len(rays) else 1
    packed = torch.arange(width, device=mask.device)[None, :] < counts[:, None]
    s = torch.zeros(len(rays), width, device=s.device, dtype=s.dtype).masked_scatter(packed, s_kept)
    return RaySamples(s=s, mask=packed, points=points, step_m=step_m, unit_directions=unit, direction_norm=norm)
