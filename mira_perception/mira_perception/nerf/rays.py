"""Cameras to rays, and rays against the workspace box.

A ray is ``x(t) = o + t d``. Directions are kept as the camera model gives them, so ``t`` is
the depth each camera model means: z-depth along the optical axis for a perspective camera
(``d = R [(u - cx) / fx, (v - cy) / fy, 1]``) and distance from the view plane for an
orthographic view (``d = R [0, 0, 1]``, unit). Pixel (u, v) is column u, row v, centred at
the continuous point (u, v) (mira_common.camera).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mira_common.camera import CameraIntrinsics
from mira_common.views import OrthographicView


@dataclass(frozen=True)
class Box:
    """Axis-aligned box in base_link, metres: the only region the field represents.

    The default top is the tallest task part (0.16 m: place-red-in-green's raised cube, out of
    distribution, over 20 seeds) plus a margin; the height, 0.24 m, is a whole number of 16, 8, 4
    and 2 mm cells (voxel and occupancy grids stay aligned). A taller box lets the field explain the images
    with a layer just under the capture ring (0.4 m) instead of the table."""

    lo: tuple[float, float, float] = (0.2, -0.5, -0.02)
    hi: tuple[float, float, float] = (0.8, 0.5, 0.22)

    def __post_init__(self) -> None:
        if not all(np.isfinite(self.lo + self.hi)) or any(h <= lo for lo, h in zip(self.lo, self.hi)):
            raise ValueError(f"invalid box lo={self.lo} hi={self.hi}")

    @property
    def size(self) -> np.ndarray:
        return np.asarray(self.hi) - np.asarray(self.lo)


@dataclass
class RayBundle:
    """R rays: origins (R, 3), directions (R, 3) (not necessarily unit), near/far (R,) in t."""

    origins: torch.Tensor
    directions: torch.Tensor
    near: torch.Tensor
    far: torch.Tensor

    def __len__(self) -> int:
        return self.origins.shape[0]

    def __getitem__(self, index) -> RayBundle:
        return RayBundle(self.origins[index], self.directions[index], self.near[index], self.far[index])

    def to(self, device: torch.device | str) -> RayBundle:
        return RayBundle(self.origins.to(device), self.directions.to(device), self.near.to(device), self.far.to(device))

    @staticmethod
    def cat(bundles: list[RayBundle]) -> RayBundle:
        return RayBundle(
            torch.cat([b.origins for b in bundles]),
            torch.cat([b.directions for b in bundles]),
            torch.cat([b.near for b in bundles]),
            torch.cat([b.far for b in bundles]),
        )


def _pixel_grid(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return u.ravel(), v.ravel()  # row-major: ray index = v * width + u


def _check_pose(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"pose must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-4:
        raise ValueError("pose rotation is not orthonormal")
    return T


def perspective_rays(
    T_base_camera: np.ndarray, intrinsics: CameraIntrinsics, near_m: float = 0.0, far_m: float = 10.0
) -> RayBundle:
    """H*W rays of a pinhole camera in row-major pixel order; t is z-depth in metres."""
    T = _check_pose(T_base_camera)
    k = intrinsics
    u, v = _pixel_grid(k.width, k.height)
    d_cam = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=1)
    d = d_cam @ T[:3, :3].T
    o = np.broadcast_to(T[:3, 3], d.shape)
    n = len(u)
    return RayBundle(
        torch.from_numpy(np.ascontiguousarray(o, dtype=np.float32)),
        torch.from_numpy(d.astype(np.float32)),
        torch.full((n,), float(near_m)),
        torch.full((n,), float(far_m)),
    )


def orthographic_rays(view: OrthographicView) -> RayBundle:
    """H*W parallel rays of an orthographic view in row-major pixel order; t is depth from the view plane."""
    T = _check_pose(view.T_base_view)
    if not (view.pixel_size_m > 0 and view.width > 0 and view.height > 0 and view.far_m > view.near_m):
        raise ValueError(f"invalid orthographic view {view.width}x{view.height} near/far {view.near_m}/{view.far_m}")
    u, v = _pixel_grid(view.width, view.height)
    offsets = np.stack([(u - view.cx) / view.fx, (v - view.cy) / view.fx, np.zeros_like(u)], axis=1)
    o = T[:3, 3] + offsets @ T[:3, :3].T
    d = np.broadcast_to(T[:3, 2], o.shape)
    n = len(u)
    return RayBundle(
        torch.from_numpy(o.astype(np.float32)),
        torch.from_numpy(np.ascontiguousarray(d, dtype=np.float32)),
        torch.full((n,), float(view.near_m)),
        torch.full((n,), float(view.far_m)),
    )


def intersect_box(rays: RayBundle, box: Box) -> tuple[torch.Tensor, torch.Tensor]:
    """Slab test: (t_enter, t_exit) of each ray inside ``box`` and [near, far]; t_exit <= t_enter when it misses."""
    lo = torch.tensor(box.lo, dtype=rays.origins.dtype, device=rays.origins.device)
    hi = torch.tensor(box.hi, dtype=rays.origins.dtype, device=rays.origins.device)
    d = rays.directions
    # Axis-parallel components: a tiny signed value keeps the slab test exact without branches.
    d = torch.where(d.abs() < 1e-12, torch.full_like(d, 1e-12), d)
    inv = 1.0 / d
    t_a = (lo - rays.origins) * inv
    t_b = (hi - rays.origins) * inv
    t_enter = torch.minimum(t_a, t_b).amax(dim=1).maximum(rays.near)
    t_exit = torch.maximum(t_a, t_b).amin(dim=1).minimum(rays.far)
    return t_enter, t_exit
