"""Network inputs of a rendered view: RGB centred on zero, depth relative to the workspace centre,
and the surface slope seen in the view.

The slope channel is |grad depth| in metres per metre (the tangent of the angle between the view
axis and the surface normal), from a 5 x 5 box-smoothed depth. It is what tells views apart: the
view aligned with a part's face sees that face flat. Being a magnitude it does not change when the
view is turned about its axis, so rotation augmentation stays exact.

Switches (each measured; the evidence is in docs/design_notes.md, "Network inputs"):

- ``table_relative``: depth is the distance along each ray to the table plane
  (``z = table_height_m``), so the table looks the same from every view.
- ``pick_relief``: one more channel, the depth's mean over a ``relief_window_px`` square minus the
  depth (raised parts positive, cavities negative), zero on any plane whatever its tilt; the pick
  network reads it in the depth's place.
- ``mask_table`` (needs ``table_relative``): every channel reads zero where the view sees the
  table, whose look changes with the view's tilt.
- ``no_surface_rgb``: pixels where no surface was hit read mid-grey instead of the NeRF's
  background colour, which changes with fit length and is no cue.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from mira_common.cell_geometry import DEFAULT_WORKSPACE
from mira_common.views import View


@dataclass(frozen=True)
class InputConfig:
    # Depth is measured from each view plane; subtracting the depth of this point makes the table
    # read about zero in every view, whatever the standoff.
    center_base: tuple[float, float, float] = field(default_factory=lambda: DEFAULT_WORKSPACE.center)
    depth_scale_m: float = 0.1
    depth_clip: float = 5.0  # in units of depth_scale_m: background and far-away rays saturate
    slope_channel: bool = True
    slope_clip: float = 1.5  # tan 56 deg: part edges and background jumps saturate
    table_relative: bool = False
    table_height_m: float = DEFAULT_WORKSPACE.table_height_m
    table_band_m: float = 0.004  # points this close to the table plane are table (NeRF depth noise ~2 mm)
    pick_relief: bool = False  # append a relief channel the pick reads instead of the depth (module doc)
    mask_table: bool = False  # every channel zero on the table (module doc; needs table_relative)
    relief_window_px: int = 15  # 47 mm at 3.125 mm a pixel: wider than the L's 30 mm arm
    relief_scale_m: float = 0.02  # the 30 mm block reads ~1, NeRF depth noise ~0.1
    # RGB (in [0, 1]) that pixels where no surface was hit read as; None: the render's colour there,
    # the NeRF's background model, which a fit learns late (module doc).
    no_surface_rgb: float | None = None

    def __post_init__(self) -> None:
        if self.mask_table and not self.table_relative:
            raise ValueError("mask_table needs table_relative (the table is found from the table-relative depth)")

    @property
    def relief_channel(self) -> bool:
        return self.pick_relief

    @property
    def channels(self) -> int:
        return self._base_channels + int(self.relief_channel)

    @property
    def _base_channels(self) -> int:
        return 5 if self.slope_channel else 4  # RGB, depth (and slope)

    @property
    def pick_channels(self) -> tuple[int, ...]:
        """The channels the pick network reads: RGB, depth or relief (and slope)."""
        base = self.transport_channels
        return (0, 1, 2, self.channels - 1, *base[4:]) if self.pick_relief else base

    @property
    def transport_channels(self) -> tuple[int, ...]:
        """The channels the Transport's networks read: RGB, depth (and slope)."""
        return tuple(range(self._base_channels))


def center_depth_m(view: View, center_base: Sequence[float]) -> float:
    return float(view.point_to_pixel(np.asarray(center_base, dtype=float))[2])


def table_depth_m(view: View, height: int, width: int, table_height_m: float) -> np.ndarray:
    """(H, W) depth along each pixel's ray at which it meets the plane ``z = table_height_m`` (base
    frame); inf for rays parallel to it. A point's base z is linear in its depth, for either
    projection, so two points of each ray give it."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    z0, z1 = (view.pixel_to_point(u, v, np.full_like(u, d))[..., 2] for d in (0.0, 1.0))
    dz = z1 - z0
    with np.errstate(divide="ignore"):
        return np.where(np.abs(dz) > 1e-9, (table_height_m - z0) / dz, np.inf)


def depth_slope(depth_m: torch.Tensor, pixel_size_m: torch.Tensor, smooth_px: int = 5) -> torch.Tensor:
    """(V, H, W) finite depth in metres, (V,) pixel sizes -> (V, H, W) |grad depth| (m/m)."""
    half = smooth_px // 2
    d = F.avg_pool2d(F.pad(depth_m[:, None], (half,) * 4, mode="replicate"), smooth_px, stride=1)
    d = F.pad(d, (1, 1, 1, 1), mode="replicate")[:, 0]
    step = 2.0 * pixel_size_m[:, None, None]  # central differences
    du = (d[:, 1:-1, 2:] - d[:, 1:-1, :-2]) / step
    dv = (d[:, 2:, 1:-1] - d[:, :-2, 1:-1]) / step
    return torch.sqrt(du * du + dv * dv)


def relief(depth_m: torch.Tensor, window_px: int) -> torch.Tensor:
    """(V, H, W) finite depth -> (V, H, W) its mean over a ``window_px`` square (replicated at the
    border) minus itself: zero on any plane, positive on what stands out toward the view."""
    half = window_px // 2
    mean = F.avg_pool2d(F.pad(depth_m[:, None], (half,) * 4, mode="replicate"), window_px, stride=1)[:, 0]
    return mean - depth_m


def _clipped(d: np.ndarray, config: InputConfig) -> np.ndarray:
    """Depth in units of ``depth_scale_m``, finite: rays that hit nothing saturate."""
    d = np.nan_to_num(d, nan=config.depth_clip, posinf=config.depth_clip, neginf=-config.depth_clip)
    return np.clip(d, -config.depth_clip, config.depth_clip)


def view_inputs(
    rgb: np.ndarray, depth_m: np.ndarray, views: Sequence[View], config: InputConfig = InputConfig()
) -> torch.Tensor:
    """(V, H, W, 3) RGB in [0, 1] and (V, H, W) depth in metres -> (V, C, H, W) float32 inputs."""
    rgb = np.asarray(rgb, dtype=np.float32)
    depth_m = np.asarray(depth_m, dtype=np.float32)
    if rgb.ndim != 4 or rgb.shape[-1] != 3 or depth_m.shape != rgb.shape[:3] or len(views) != rgb.shape[0]:
        raise ValueError(
            f"expected (V,H,W,3) rgb, (V,H,W) depth and V views; got {rgb.shape}, {depth_m.shape}, {len(views)}"
        )
    if config.no_surface_rgb is not None:
        rgb = np.where(np.isfinite(depth_m)[..., None], rgb, np.float32(config.no_surface_rgb))
    offsets = np.array([center_depth_m(view, config.center_base) for view in views], dtype=np.float32)
    d_center = _clipped((depth_m - offsets[:, None, None]) / config.depth_scale_m, config)
    if config.table_relative:
        table = np.stack([table_depth_m(view, *depth_m.shape[1:], config.table_height_m) for view in views])
        d = _clipped((depth_m - table) / config.depth_scale_m, config).astype(np.float32)
        # depth differences along a view's axis times its base-z component are heights
        axis_z = np.abs([view.direction[2] for view in views])[:, None, None]
        on_table = np.abs(depth_m - table) * axis_z < config.table_band_m  # false where nothing was hit
    else:
        d = d_center
    channels = [torch.from_numpy(np.ascontiguousarray(rgb.transpose(0, 3, 1, 2) - 0.5)), torch.from_numpy(d[:, None])]
    if config.slope_channel:
        pixel_size = torch.tensor([view.pixel_size_m for view in views], dtype=torch.float32)
        # the slope of the depth itself, whichever reference the depth channel has
        slope = depth_slope(torch.from_numpy(d_center) * config.depth_scale_m, pixel_size).clamp(max=config.slope_clip)
        if config.table_relative:
            slope = slope.masked_fill(torch.from_numpy(on_table), 0.0)
        channels.append(slope[:, None])
    if config.relief_channel:
        # from the clipped depth: rays that hit nothing read as a far plane, not as a cliff of inf
        rel = relief(
            torch.from_numpy(d_center) * (config.depth_scale_m / config.relief_scale_m), config.relief_window_px
        )
        channels.append(rel.clamp(-config.depth_clip, config.depth_clip)[:, None])
    x = torch.cat(channels, dim=1)
    if config.mask_table:
        x = x.masked_fill(torch.from_numpy(on_table)[:, None], 0.0)
    return x.contiguous()
