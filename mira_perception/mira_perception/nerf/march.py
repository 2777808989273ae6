"""Rendering without gradients: per-ray occupied intervals, then compacted marching.

Each ray is sampled only between the first and the last occupied cell it can meet. For an
orthographic view those bounds come from splatting the occupied cells' boxes into the image
(a min/max depth buffer: cost grows with occupied cells, not with rays times steps); for other
rays from the occupied cells' bounding box. Rays are then marched a few steps at a time and
dropped once their transmittance falls below a threshold, so an opaque surface costs a handful
of field evaluations whatever lies behind it. Median and expected depth are accumulated on the way.
"""

from __future__ import annotations

import math

import torch

from mira_common.views import OrthographicView
from mira_perception.nerf.field import RadianceField
from mira_perception.nerf.occupancy import OccupancyGrid
from mira_perception.nerf.rays import RayBundle, intersect_box
from mira_perception.nerf.rendering import RenderOutput


def _empty_interval(n: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.full((n,), math.inf, device=device), torch.full((n,), -math.inf, device=device)


def orthographic_intervals(
    occupancy: OccupancyGrid, view: OrthographicView, cells: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """(t_first, t_last) per pixel (row-major) of the occupied cells' boxes along the view's rays;
    (inf, -inf) where a ray meets none. ``cells``: the centres to splat; by default the boundary
    cells, which bound both ends (a ray through an interior cell enters and leaves its blob
    through boundary cells)."""
    device = occupancy.device
    h_px, w_px = view.height, view.width
    t_first, t_last = _empty_interval(h_px * w_px, device)
    centres = occupancy.boundary_centres() if cells is None else cells
    if centres.shape[0] == 0:
        return t_first, t_last
    R = torch.tensor(view.T_base_view[:3, :3], dtype=torch.float32, device=device)
    t = torch.tensor(view.T_base_view[:3, 3], dtype=torch.float32, device=device)
    local = (centres - t) @ R  # R^T (c - t), row-wise
    ext = (0.5 * occupancy.cell) @ R.abs()  # half extent of a cell along the view's x, y, depth axes
    p = view.pixel_size_m
    uc, vc = local[:, 0] / p + view.cx, local[:, 1] / p + view.cy
    # A hair of slack: pixel centres that sit exactly on a cell face must not fall between cells.
    ru, rv = float(ext[0]) / p + 1e-3, float(ext[1]) / p + 1e-3
    du = torch.arange(2 * math.ceil(ru) + 1, device=device, dtype=torch.float32)
    dv = torch.arange(2 * math.ceil(rv) + 1, device=device, dtype=torch.float32)
    u = torch.ceil(uc - ru)[:, None] + du[None, :]  # (N, nu) pixel columns whose centre the box covers
    v = torch.ceil(vc - rv)[:, None] + dv[None, :]
    ok_u = (u <= (uc + ru)[:, None]) & (u >= 0) & (u < w_px)
    ok_v = (v <= (vc + rv)[:, None]) & (v >= 0) & (v < h_px)
    ok = ok_v[:, :, None] & ok_u[:, None, :]  # (N, nv, nu)
    pix = (v[:, :, None] * w_px + u[:, None, :]).expand_as(ok)[ok].long()
    cell_of = torch.arange(centres.shape[0], device=device)[:, None, None].expand_as(ok)[ok]
    z, ez = local[:, 2], float(ext[2]) + 1e-5
    t_first.scatter_reduce_(0, pix, (z - ez)[cell_of], reduce="amin")
    t_last.scatter_reduce_(0, pix, (z + ez)[cell_of], reduce="amax")
    return t_first, t_last


def box_intervals(
    rays: RayBundle, occupancy: OccupancyGrid | None, field: RadianceField
) -> tuple[torch.Tensor, torch.Tensor]:
    """(t_enter, t_exit) of each ray in the occupied cells' bounding box (or the field's box)."""
    box = field.box if occupancy is None else occupancy.bounds
    if box is None:
        return _empty_interval(len(rays), rays.origins.device)
    return intersect_box(rays, box)


@torch.no_grad()
def march_rays(
    field: RadianceField,
    occupancy: OccupancyGrid | None,
    rays: RayBundle,
    t_start: torch.Tensor,
    t_end: torch.Tensor,
    step_m: float,
    group: int = 8,
    min_transmittance: float = 1e-3,
    min_color_weight: float = 1e-4,
    surface_opacity: float = 0.5,
) -> RenderOutput:
    """Composite rays between t_start and t_end (ray parameter t; clipped to near/far and the box).
    Median depth: where the accumulated opacity reaches ``surface_opacity``; NaN where it never does."""
    level = float(surface_opacity)
    n = len(rays)
    device = rays.origins.device
    norm = rays.directions.norm(dim=1)
    unit = rays.directions / norm[:, None]
    t_box0, t_box1 = intersect_box(rays, field.box)  # also clips to near/far
    s0 = torch.maximum(t_start, t_box0) * norm  # metric distance along the unit direction
    s1 = torch.minimum(t_end, t_box1) * norm
    rgb = torch.zeros(n, 3, device=device)
    acc = torch.zeros(n, device=device)
    depth_sum = torch.zeros(n, device=device)
    median = torch.full((n,), math.nan, device=device)
    trans = torch.ones(n, device=device)
    active = torch.nonzero(s1 > s0).flatten()
    offsets = (torch.arange(group, device=device, dtype=torch.float32) + 0.5) * step_m
    evaluated, g = 0, 0
    while active.numel() > 0:
        s = s0[active, None] + g * group * step_m + offsets[None, :]  # (A, G)
        end = s1[active]
        pts = rays.origins[active, None, :] + s[..., None] * unit[active, None, :]
        valid = s < end[:, None]
        if occupancy is not None:
            valid &= occupancy.query(pts)
        od = torch.zeros_like(s)
        if bool(valid.any()):
            od[valid] = field.density(pts[valid]) * step_m
            evaluated += int(valid.sum())
        cum = torch.cumsum(od, dim=1)
        t_before = trans[active, None] * torch.exp(-(cum - od))
        w = t_before * (1.0 - torch.exp(-od))
        cmask = w > min_color_weight
        if bool(cmask.any()):
            col = torch.zeros(*s.shape, 3, device=device)
            col[cmask] = field.color(pts[cmask])
            rgb.index_add_(0, active, (w[..., None] * col).sum(dim=1))
        acc_before = acc[active]
        cum_w = acc_before[:, None] + torch.cumsum(w, dim=1)
        crossed = cum_w >= level
        newly = crossed[:, -1] & (acc_before < level)
        if bool(newly.any()):
            rows = torch.nonzero(newly).flatten()
            k = crossed[rows].float().argmax(dim=1, keepdim=True)
            before = (cum_w[rows].gather(1, k) - w[rows].gather(1, k)).squeeze(1)
            tk = t_before[rows].gather(1, k).squeeze(1).clamp(min=1e-12)
            sig = (od[rows].gather(1, k).squeeze(1) / step_m).clamp(min=1e-12)
            # Inside step k (piecewise-constant density): before + tk (1 - exp(-sig x)) = level.
            frac = ((level - before) / tk).clamp(0.0, 1.0 - 1e-7)
            x = (-torch.log1p(-frac) / sig).clamp(0.0, step_m)
            median[active[rows]] = s[rows].gather(1, k).squeeze(1) - 0.5 * step_m + x
        acc[active] = cum_w[:, -1]
        depth_sum.index_add_(0, active, (w * s).sum(dim=1))
        t_after = trans[active] * torch.exp(-cum[:, -1])
        trans[active] = t_after
        keep = (t_after > min_transmittance) & (s[:, -1] + step_m < end)
        active = active[keep]
        g += 1
    rgb = rgb + (1.0 - acc)[:, None] * field.background(unit)
    hit = acc >= level
    nan = torch.full_like(acc, math.nan)
    expected = torch.where(hit, depth_sum / acc.clamp(min=1e-12) / norm, nan)
    median = torch.where(hit, median / norm, nan)
    return RenderOutput(rgb, acc, expected, median, evaluated)


def cat_outputs(outs: list[RenderOutput], device: torch.device) -> RenderOutput:
    if not outs:
        e = torch.zeros(0, device=device)
        return RenderOutput(torch.zeros(0, 3, device=device), e, e, e, 0)
    return RenderOutput(
        torch.cat([o.rgb for o in outs]),
        torch.cat([o.opacity for o in outs]),
        torch.cat([o.depth_expected for o in outs]),
        torch.cat([o.depth_median for o in outs]),
        sum(o.samples for o in outs),
    )
