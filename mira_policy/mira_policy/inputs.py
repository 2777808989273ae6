"""Network inputs of a rendered view: RGB centred on zero and depth relative to the workspace centre."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from mira_common.cell_geometry import DEFAULT_WORKSPACE
from mira_common.views import OrthographicView


@dataclass(frozen=True)
class InputConfig:
    # Depth is measured from each view plane; subtracting the depth of this point makes the table
    # read about zero in every view, whatever the standoff.
    center_base: tuple[float, float, float] = field(default_factory=lambda: DEFAULT_WORKSPACE.center)
    depth_scale_m: float = 0.1
    depth_clip: float = 5.0  # in units of depth_scale_m: background and far-away rays saturate


def center_depth_m(view: OrthographicView, center_base: Sequence[float]) -> float:
    return float(view.point_to_pixel(np.asarray(center_base, dtype=float))[2])


def view_inputs(
    rgb: np.ndarray, depth_m: np.ndarray, views: Sequence[OrthographicView], config: InputConfig = InputConfig()
) -> torch.Tensor:
    """(V, H, W, 3) RGB in [0, 1] and (V, H, W) depth in metres -> (V, 4, H, W) float32 inputs."""
    rgb = np.asarray(rgb, dtype=np.float32)
    depth_m = np.asarray(depth_m, dtype=np.float32)
    if rgb.ndim != 4 or rgb.shape[-1] != 3 or depth_m.shape != rgb.shape[:3] or len(views) != rgb.shape[0]:
        raise ValueError(
            f"expected (V,H,W,3) rgb, (V,H,W) depth and V views; got {rgb.shape}, {depth_m.shape}, {len(views)}"
        )
    offsets = np.array([center_depth_m(view, config.center_base) for view in views], dtype=np.float32)
    d = (depth_m - offsets[:, None, None]) / config.depth_scale_m
    d = np.clip(np.nan_to_num(d, nan=config.depth_clip, posinf=config.depth_clip, neginf=-config.depth_clip),
                -config.depth_clip, config.depth_clip)  # fmt: skip
    x = np.concatenate([rgb.transpose(0, 3, 1, 2) - 0.5, d[:, None]], axis=1)
    return torch.from_numpy(np.ascontiguousarray(x))
