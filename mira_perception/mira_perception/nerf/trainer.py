"""Fitting a radiance field to a capture set under an iteration and a wall-time budget.

The fit can start before the capture ends (``fit_stream``): once half the views have landed it
trains on those, takes each new one as it lands, and keeps the finest stages of its budget for
the whole capture.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch

from mira_common.capture_set import CaptureSet
from mira_common.torch_device import torch_device
from mira_perception.nerf.field import FieldConfig, RadianceField
from mira_perception.nerf.occupancy import OccupancyGrid
from mira_perception.nerf.rays import Box, RayBundle, intersect_box, perspective_rays
from mira_perception.nerf.rendering import render_samples
from mira_perception.nerf.sampler import sample_rays
from mira_perception.nerf.scene import Scene
from mira_perception.nerf.view_stream import CaptureAbandoned, ViewStream

# progress(iteration, loss, psnr_db, elapsed_s)
ProgressFn = Callable[[int, float, float, float], None]


@dataclass
class FitConfig:
    field: FieldConfig = field(default_factory=FieldConfig)
    device: str | None = None  # None: CUDA when available, else CPU
    time_budget_s: float = 60.0
    max_iterations: int = 100_000
    image_scale: float = 0.5  # training images are area-downsampled by this factor
    batch_rays: int = 4096
    warmup_batch_rays: int = 1024  # before the occupancy grid has pruned anything every ray is long
    # Coarse to fine: (fraction of the budget elapsed, voxel size m); the first entry starts at 0.
    voxel_schedule: tuple[tuple[float, float], ...] = ((0.0, 0.016), (0.15, 0.008), (0.4, 0.004))
    # Ray-marching step as a fraction of the current voxel size. One voxel (jittered): half the
    # samples of 0.5, so ~1.6x the iterations in a budget, which gained more than the finer step
    # (README, NeRF: 60 s fits, held-out 26.4 -> 27.9 dB, object depth 4.1 -> 3.3 mm).
    step_per_voxel: float = 1.0
    render_step_per_voxel: float = 1.0  # the fitted Scene's default step
    render_haze_opacity: float = 0.0  # the fitted Scene's haze_opacity (baked.py)
    render_workers: int = 2  # the Scene's threads marching ray chunks (bench/render_workers.py)
    lr_grid: float = 0.04
    lr_basis: float = 0.005
    adam_eps: float = 1e-15  # tiny density gradients stall at 1e-8 (NERF_CPU_NOTES)
    occupancy_cell_m: float = 0.008
    occupancy_warmup_iters: int = 16
    occupancy_every: int = 16
    occupancy_opacity: float = 1e-2  # prune cells less opaque than this over one step
    # Until this fraction of the budget the threshold follows the mean opacity (nothing is opaque yet).
    occupancy_relative_until: float = 1.0
    # From this fraction on, also carve cells no training ray reaches with this transmittance.
    carve_from: float = 2.0
    carve_min_visibility: float = 1e-2
    # Sparsity prior: mean opacity of one step at random occupied points, times this weight, is
    # added to the loss. It empties mid-air floaters that the ring of views leaves ambiguous.
    sparsity_weight: float = 0.0
    sparsity_points: int = 8192
    tv_density_weight: float = 0.0
    tv_color_weight: float = 0.0
    # The box's floor lies under the table top (cell_geometry: table at z = 0), so nothing can be
    # seen through it: a training ray that leaves the box through its floor composites no learnt
    # background (black) from this fraction of the budget on. Otherwise the background, which
    # knows only directions, supplies the mean table colour, the field leaves patches of the table
    # half transparent, and those pixels get no depth. Black is wrong for every view at once, so
    # the photometric loss, not an opacity prior, decides where the missing matter goes.
    opaque_floor_from: float = 2.0  # off: with 20-60 s fits it pulled density up the rays (measured)
    min_transmittance: float = 1e-4  # samples behind this get neither evaluation nor gradient
    near_m: float = 0.02
    far_m: float = 5.0
    progress_every: int = 25
    seed: int = 0
    # A streamed fit starts once this share of the capture's views has landed (half the circle):
    # iterations on the first few views of one side leave geometry the rest do not undo
    # (docs/design_notes.md, "A fit that starts while the arm moves").
    stream_start_fraction: float = 0.5
    # While views still land, the fit goes no further than this fraction of its budget and then
    # waits for the rest: the finest voxel stage (and most iterations) see the whole capture.
    streaming_budget_fraction: float = 0.4
    stream_silence_s: float = 60.0  # a capture with no new view for this long is abandoned


@dataclass
class FitStats:
    iterations: int
    elapsed_s: float
    final_loss: float
    final_psnr_db: float  # on the last training batches (smoothed)
    occupancy_fraction: float
    samples_per_s: float
    device: str
    history: list[tuple[int, float, float, float]] = field(default_factory=list)  # (it, elapsed, loss, psnr)
    # Streamed: seconds from the first iteration to the last view landing (0: every view was there).
    while_capturing_s: float = 0.0


def _check_capture_set(capture_set: CaptureSet) -> None:
    if not isinstance(capture_set, CaptureSet):
        raise ValueError(f"expected a CaptureSet, got {type(capture_set).__name__}")
    capture_set.validate()  # empty set, image/intrinsics mismatch, non-finite or non-rigid poses


def _training_rays(
    capture_set: CaptureSet, scale: float, near_m: float, far_m: float
) -> tuple[RayBundle, torch.Tensor]:
    k = capture_set.intrinsics if scale == 1.0 else capture_set.intrinsics.scaled(scale)
    bundles, colors = [], []
    for image, T in zip(capture_set.images, capture_set.T_base_camera):
        if scale != 1.0:
            image = cv2.resize(image, (k.width, k.height), interpolation=cv2.INTER_AREA)
        bundles.append(perspective_rays(T, k, near_m, far_m))
        colors.append(torch.from_numpy(image.reshape(-1, 3).astype(np.float32) / 255.0))
    return RayBundle.cat(bundles), torch.cat(colors)


def rays_through_floor(rays: RayBundle, box: Box) -> torch.Tensor:
    """(R,) bool: the ray crosses the box and leaves it through the bottom face."""
    t_enter, t_exit = intersect_box(rays, box)
    z_exit = rays.origins[:, 2] + t_exit * rays.directions[:, 2]
    return (t_exit > t_enter) & (z_exit <= box.lo[2] + 1e-4) & (rays.directions[:, 2] < 0)


def fit_scene(
    capture_set: CaptureSet, config: FitConfig | None = None, progress: ProgressFn | None = None
) -> tuple[Scene, FitStats]:
    """Fit a field to the posed images; stops at ``max_iterations`` or ``time_budget_s``."""
    _check_capture_set(capture_set)
    return fit_stream(ViewStream.of(capture_set), config, progress)


def fit_stream(
    stream: ViewStream, config: FitConfig | None = None, progress: ProgressFn | None = None
) -> tuple[Scene, FitStats]:
    """Fit a field to the views of ``stream`` while they land; ends as ``fit_scene`` does, never
    before the capture is complete (the time budget runs from then). CaptureAbandoned if the
    capture fails or goes silent, or if the stream is failed later (``ViewStream.fail``: how a
    fit is cancelled)."""
    config = config or FitConfig()
    if not (config.time_budget_s > 0 and config.max_iterations > 0 and config.batch_rays > 0):
        raise ValueError("time budget, iteration budget and batch size must be positive")
    if config.render_workers < 1:  # checked before the fit, not after its whole budget
        raise ValueError(f"render_workers must be >= 1, got {config.render_workers}")
    if not (0 < config.image_scale <= 1.0):
        raise ValueError(f"image_scale must be in (0, 1], got {config.image_scale}")
    schedule = sorted(config.voxel_schedule)
    if not schedule or schedule[0][0] != 0.0:
        raise ValueError("voxel_schedule must start at fraction 0.0")
    for name in ("stream_start_fraction", "streaming_budget_fraction"):
        if not (0.0 <= getattr(config, name) <= 1.0):
            raise ValueError(f"{name} must be in [0, 1], got {getattr(config, name)}")
    start = time.perf_counter()
    device = torch_device(config.device)
    gen = torch.Generator(device="cpu").manual_seed(config.seed)
    dev_gen = torch.Generator(device=device).manual_seed(config.seed)

    rays: RayBundle | None = None
    target = floor_rays = torch.empty(0, device=device)
    taken = 0

    def take_views(wait_s: float) -> tuple[bool, bool]:
        """(whether new views joined the training rays, whether the capture is complete)."""
        nonlocal taken, rays, target, floor_rays
        new, complete = stream.views_after(taken, wait_s)
        if new is None:
            return False, complete
        new_rays, new_target = _training_rays(new, config.image_scale, config.near_m, config.far_m)
        new_rays, new_target = new_rays.to(device), new_target.to(device)
        new_floor = rays_through_floor(new_rays, config.field.box)
        rays = new_rays if rays is None else RayBundle.cat([rays, new_rays])
        target, floor_rays = torch.cat([target, new_target]), torch.cat([floor_rays, new_floor])
        taken += len(new)
        return True, complete

    complete, while_capturing_s = False, 0.0
    while not complete and (taken == 0 or taken < config.stream_start_fraction * stream.expected_views):
        landed, complete = take_views(config.stream_silence_s)
        if not landed and not complete:
            raise CaptureAbandoned(f"no view landed in {config.stream_silence_s:.0f} s after view {taken}")
    budget_start = start  # the time budget runs from the end of the capture (reset below if it streams)
    first_step = time.perf_counter()

    field_model = RadianceField(config.field, schedule[0][1], generator=gen).to(device)
    occupancy = OccupancyGrid(config.field.box, config.occupancy_cell_m, device)
    stage = 0

    def make_optimizer() -> torch.optim.Optimizer:
        groups = field_model.parameter_groups(config.lr_grid, config.lr_basis)
        return torch.optim.Adam(groups, eps=config.adam_eps, betas=(0.9, 0.99), fused=True)

    optimizer = make_optimizer()
    history: list[tuple[int, float, float, float]] = []
    it, total_samples, loss_ema = 0, 0, None
    elapsed = 0.0
    while it < config.max_iterations or not complete:
        if not complete:
            cap = config.streaming_budget_fraction * config.max_iterations
            wait_s = config.stream_silence_s if it >= cap else 0.0
            landed, complete = take_views(wait_s)
            if not landed and not complete and wait_s > 0:
                raise CaptureAbandoned(f"no view landed in {wait_s:.0f} s after view {taken}")
            if complete:
                budget_start = time.perf_counter()
                while_capturing_s = budget_start - first_step
        else:
            stream.check()  # abandoned after the capture: the fit was cancelled
        elapsed = time.perf_counter() - budget_start if complete else 0.0
        if elapsed >= config.time_budget_s:
            break
        frac = max(elapsed / config.time_budget_s, it / config.max_iterations)
        if not complete:
            frac = min(frac, config.streaming_budget_fraction)
        if stage + 1 < len(schedule) and frac >= schedule[stage + 1][0]:
            stage += 1
            field_model.upsample(schedule[stage][1])
            optimizer = make_optimizer()
        step_m = config.step_per_voxel * field_model.voxel_size_m

        n_batch = config.warmup_batch_rays if it < 2 * config.occupancy_warmup_iters else config.batch_rays
        idx = torch.randint(0, len(rays), (n_batch,), device=device, generator=dev_gen)
        batch = rays[idx]
        samples = sample_rays(batch, field_model.box, occupancy, step_m, jitter=True, generator=dev_gen)
        out = render_samples(field_model, samples, config.min_transmittance, with_depth=False, visibility=occupancy)
        rgb = out.rgb
        if frac >= config.opaque_floor_from:
            floor = floor_rays[idx]
            seen_through = (1.0 - out.opacity[:, None]) * field_model.background(samples.unit_directions)
            rgb = torch.where(floor[:, None], rgb - seen_through, rgb)
        loss = torch.mean((rgb - target[idx]) ** 2)
        photo = loss.detach()
        if config.sparsity_weight > 0:
            lo, hi = field_model.lo, field_model.hi
            pts = lo + torch.rand(config.sparsity_points, 3, device=device, generator=dev_gen) * (hi - lo)
            pts = pts[occupancy.query(pts)]
            if pts.shape[0]:
                alpha = 1.0 - torch.exp(-field_model.density(pts) * step_m)
                loss = loss + config.sparsity_weight * alpha.mean()
        if config.tv_density_weight > 0 or config.tv_color_weight > 0:
            tv_density, tv_color = field_model.total_variation()
            loss = loss + config.tv_density_weight * tv_density + config.tv_color_weight * tv_color
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        it += 1
        total_samples += out.samples

        if it >= config.occupancy_warmup_iters and it % config.occupancy_every == 0:
            occupancy.update(
                field_model.density_on_grid,
                step_m,
                config.occupancy_opacity,
                relative=frac < config.occupancy_relative_until,
                min_visibility=config.carve_min_visibility if frac >= config.carve_from else None,
                prior_mask=field_model.support_mask(occupancy.shape),
            )
        lv = float(photo)
        loss_ema = lv if loss_ema is None else 0.9 * loss_ema + 0.1 * lv
        if it % config.progress_every == 0 or it == 1:
            psnr = -10.0 * math.log10(max(loss_ema, 1e-12))
            history.append((it, time.perf_counter() - start, loss_ema, psnr))
            if progress is not None:
                progress(it, loss_ema, psnr, time.perf_counter() - start)

    elapsed = time.perf_counter() - start
    final = loss_ema if loss_ema is not None else float("nan")
    stats = FitStats(
        iterations=it,
        elapsed_s=elapsed,
        final_loss=final,
        final_psnr_db=-10.0 * math.log10(max(final, 1e-12)) if loss_ema is not None else float("nan"),
        occupancy_fraction=occupancy.fraction,
        samples_per_s=total_samples / max(elapsed, 1e-9),
        device=str(device),
        history=history,
        while_capturing_s=while_capturing_s,
    )
    field_model.eval()
    return (
        Scene(
            field_model,
            occupancy,
            step_per_voxel=config.render_step_per_voxel,
            haze_opacity=config.render_haze_opacity,
            render_workers=config.render_workers,
        ),
        stats,
    )
