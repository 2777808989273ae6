"""Volume rendering (paper eq. 1) and depth estimates on padded ray samples.

C(r) = sum_k T_k (1 - exp(-sigma_k delta_k)) c_k + (1 - sum_k w_k) c_background.
Two depths: the expected termination depth sum_k w_k t_k / sum_k w_k, and the median depth
where the accumulated weight crosses 0.5 (solved exactly inside the crossing step for a
piecewise-constant density). Both are NaN where the accumulated opacity stays below 0.5.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mira_perception.nerf.field import RadianceField
from mira_perception.nerf.occupancy import OccupancyGrid
from mira_perception.nerf.rays import RayBundle
from mira_perception.nerf.sampler import RaySamples, sample_rays


@dataclass
class RenderOutput:
    rgb: torch.Tensor  # (R, 3) in [0, 1], background composited
    opacity: torch.Tensor  # (R,) accumulated weight of the field (no background)
    depth_expected: torch.Tensor  # (R,) in the rays' t units, NaN where opacity < 0.5
    depth_median: torch.Tensor  # (R,)
    samples: int  # field evaluations used


def weights_from_density(optical_depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(R, K) sigma * delta -> (weights (R, K), transmittance before each sample (R, K))."""
    alpha = 1.0 - torch.exp(-optical_depth)
    cum = torch.cumsum(optical_depth, dim=1)
    transmittance = torch.exp(-(cum - optical_depth))
    return transmittance * alpha, transmittance


def median_depth(
    s: torch.Tensor, optical_depth: torch.Tensor, weights: torch.Tensor, transmittance: torch.Tensor, step_m: float
) -> torch.Tensor:
    """Metric distance where the accumulated weight reaches 0.5; NaN if it never does."""
    cum = torch.cumsum(weights, dim=1)
    crossed = cum >= 0.5
    hit = crossed.any(dim=1)
    k = crossed.float().argmax(dim=1, keepdim=True)  # first crossing
    before = (cum.gather(1, k) - weights.gather(1, k)).squeeze(1)
    t_k = transmittance.gather(1, k).squeeze(1)
    sig = (optical_depth.gather(1, k).squeeze(1) / step_m).clamp(min=1e-12)
    # Inside step k: before + t_k (1 - exp(-sig x)) = 0.5.
    frac = ((0.5 - before) / t_k.clamp(min=1e-12)).clamp(0.0, 1.0 - 1e-7)
    x = (-torch.log1p(-frac) / sig).clamp(0.0, step_m)
    depth = s.gather(1, k).squeeze(1) - 0.5 * step_m + x
    return torch.where(hit, depth, torch.full_like(depth, float("nan")))


def composite(
    field: RadianceField,
    samples: RaySamples,
    sigma: torch.Tensor,
    rgb: torch.Tensor,
    rgb_mask: torch.Tensor | None = None,
    with_depth: bool = True,
) -> RenderOutput:
    """Composite densities (M,) at samples.mask and colours at rgb_mask (default: the same)."""
    r, k = samples.s.shape
    od = torch.zeros(r, k, device=sigma.device, dtype=sigma.dtype)
    od = od.masked_scatter(samples.mask, sigma * samples.step_m)
    weights, trans = weights_from_density(od)
    cmask = samples.mask if rgb_mask is None else rgb_mask
    colors = torch.zeros(r, k, 3, device=rgb.device, dtype=rgb.dtype)
    colors = colors.masked_scatter(cmask[..., None].expand(r, k, 3), rgb)
    opacity = weights.sum(dim=1)
    out_rgb = (weights[..., None] * colors).sum(dim=1)
    out_rgb = out_rgb + (1.0 - opacity)[:, None] * field.background(samples.unit_directions)
    nan = torch.full_like(opacity, float("nan"))
    if with_depth:
        with torch.no_grad():
            norm = samples.direction_norm
            expected = (weights * samples.s).sum(dim=1) / opacity.clamp(min=1e-12)
            expected = torch.where(opacity >= 0.5, expected / norm, nan)
            median = median_depth(samples.s, od, weights, trans, samples.step_m) / norm
    else:
        expected = median = nan
    return RenderOutput(out_rgb, opacity, expected, median, int(sigma.shape[0]))


def render_samples(
    field: RadianceField,
    samples: RaySamples,
    min_transmittance: float = 1e-4,
    with_depth: bool = True,
    visibility: OccupancyGrid | None = None,
) -> RenderOutput:
    """Render with two passes: density everywhere without gradients, then density and colour
    (with gradients if enabled) only where the ray is still transparent enough to matter.
    ``visibility``: an occupancy grid that records the transmittance each sample was reached with.
    Without gradients, density is evaluated once and colour only where a sample has weight."""
    if not torch.is_grad_enabled():
        sigma = field.density(samples.points)
        r, k = samples.s.shape
        od = torch.zeros(r, k, device=sigma.device).masked_scatter(samples.mask, sigma * samples.step_m)
        weights, _ = weights_from_density(od)
        cmask = samples.mask & (weights > min_transmittance * 0.1)
        pts = samples.points[cmask[samples.mask]]
        return composite(field, samples, sigma, field.color(pts), rgb_mask=cmask, with_depth=with_depth)
    if min_transmittance > 0 and samples.points.shape[0] > 0:
        with torch.no_grad():
            sigma0 = field.density(samples.points)
            r, k = samples.s.shape
            od = torch.zeros(r, k, device=sigma0.device).masked_scatter(samples.mask, sigma0 * samples.step_m)
            _, trans = weights_from_density(od)
            if visibility is not None:
                visibility.record_visibility(samples.points, trans[samples.mask])
            keep = samples.mask & (trans > min_transmittance)
            points = samples.points[keep[samples.mask]]
            # Transmittance only falls along a row, so what is kept is still a prefix of it.
            width = max(int(keep.sum(dim=1).max()), 1)
        s, unit, norm = samples.s[:, :width], samples.unit_directions, samples.direction_norm
        samples = RaySamples(s, keep[:, :width], points, samples.step_m, unit, norm)
    sigma = field.density(samples.points)
    rgb = field.color(samples.points)
    return composite(field, samples, sigma, rgb, with_depth=with_depth)


@torch.no_grad()
def render_rays(
    field: RadianceField,
    occupancy: OccupancyGrid | None,
    rays: RayBundle,
    step_m: float,
    chunk: int = 65536,
    min_transmittance: float = 1e-4,
) -> RenderOutput:
    """Render any number of rays in chunks, without gradients."""
    outs = []
    for i in range(0, len(rays), chunk):
        samples = sample_rays(rays[i : i + chunk], field.box, occupancy, step_m)
        outs.append(render_samples(field, samples, min_transmittance))
    if not outs:
        e = torch.zeros(0)
        return RenderOutput(torch.zeros(0, 3), e, e, e, 0)
    return RenderOutput(
        torch.cat([o.rgb for o in outs]),
        torch.cat([o.opacity for o in outs]),
        torch.cat([o.depth_expected for o in outs]),
        torch.cat([o.depth_median for o in outs]),
        sum(o.samples for o in outs),
    )
