"""Virtual views: what a rendered view is, for the NeRF and the policy alike.

An orthographic view casts parallel rays (the paper's orthographic ray casting):
origin ``o = t + R [(u - cx) / fx, (v - cy) / fy, 0]``, direction ``d = R [0, 0, 1]``, with
``fx = fy = 1 / pixel_size_m`` and ``(R, t) = T_base_view``. Depth is measured along ``d``
from the view plane through ``t``; ``near_m``/``far_m`` bound it (so the arm above the
workspace can be cut away).

A perspective view (the paper's ablation "perspective views instead of orthographic") is a
pinhole camera at the same pose: rays from ``t`` through ``R [(u - cx) / f, (v - cy) / f, 1]``,
depth the camera-frame z (the NeRF's perspective depth), so in both kinds a pixel's depth is its
point's coordinate along the view axis. Its focal length makes a pixel cover ``pixel_size_m``
at the standoff, so both kinds frame the workspace alike.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mira_common.frames import make_transform, rotation_x, rotation_y

# Top-down: rays along -z; image rows (v) grow along base +x and columns (u) along base +y,
# so a 160 x 320 image at 3.125 mm spans the 0.5 m x 1.0 m workspace.
R_BASE_TOPDOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
# The largest k of a k x k view grid a request may ask for (225 views; the cell's is 11).
MAX_GRID_K = 15


@dataclass(frozen=True)
class _ViewPose:
    """What every kind of view has: its pose, image size, depth range and place in the grid."""

    T_base_view: np.ndarray  # 4x4; column 2 of the rotation is the view axis (the rays' direction)
    width: int = 320
    height: int = 160
    pixel_size_m: float = 0.003125  # perspective: a pixel's footprint at the standoff
    near_m: float = 0.0
    far_m: float = 1.0
    roll_rad: float = 0.0  # tilt of this view in the grid (about base x), for bookkeeping
    pitch_rad: float = 0.0  # (about base y)

    @property
    def cx(self) -> float:
        return self.width / 2.0

    @property
    def cy(self) -> float:
        return self.height / 2.0

    @property
    def direction(self) -> np.ndarray:
        return self.T_base_view[:3, 2].copy()

    def _to_base(self, point_view: np.ndarray) -> np.ndarray:
        """(..., 3) view-frame points -> (..., 3) base_link points."""
        return self.T_base_view[:3, 3] + np.asarray(point_view) @ self.T_base_view[:3, :3].T

    def _to_view(self, point_base: np.ndarray) -> np.ndarray:
        return self.T_base_view[:3, :3].T @ (np.asarray(point_base, dtype=float) - self.T_base_view[:3, 3])


@dataclass(frozen=True)
class OrthographicView(_ViewPose):
    projection = "orthographic"

    @property
    def fx(self) -> float:
        return 1.0 / self.pixel_size_m

    def pixel_to_point(self, u, v, depth_m) -> np.ndarray:
        """3D point (base_link) seen at pixel (u, v) at ``depth_m`` along the ray; arrays give (..., 3)."""
        u, v, d = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (u, v, depth_m)))
        p = self.pixel_size_m
        return self._to_base(np.stack([(u - self.cx) * p, (v - self.cy) * p, d], axis=-1))

    def point_to_pixel(self, point_base: np.ndarray) -> tuple[float, float, float]:
        """(u, v, depth_m) of a base_link point."""
        p = self._to_view(point_base)
        return p[0] / self.pixel_size_m + self.cx, p[1] / self.pixel_size_m + self.cy, p[2]


@dataclass(frozen=True)
class PerspectiveView(_ViewPose):
    """T_base_view is the camera pose (optical frame: x along u, y along v, z forward)."""

    projection = "perspective"

    focal_px: float = 160.0

    @property
    def fx(self) -> float:
        return self.focal_px

    def pixel_to_point(self, u, v, depth_m) -> np.ndarray:
        """3D point (base_link) seen at pixel (u, v) at z-depth ``depth_m``; arrays give (..., 3)."""
        u, v, d = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (u, v, depth_m)))
        f = self.focal_px
        return self._to_base(np.stack([(u - self.cx) / f * d, (v - self.cy) / f * d, d], axis=-1))

    def point_to_pixel(self, point_base: np.ndarray) -> tuple[float, float, float]:
        """(u, v, z-depth) of a base_link point."""
        p = self._to_view(point_base)
        return self.focal_px * p[0] / p[2] + self.cx, self.focal_px * p[1] / p[2] + self.cy, p[2]


View = OrthographicView | PerspectiveView


def coarsened(view: View, factor: int) -> View:
    """The same view with ``factor`` times the pixel size: its pixel (u, v) sees what pixel
    (factor u, factor v) of ``view`` sees (the ray offsets are (u - width / 2) times the pixel)."""
    if factor < 1 or view.width % factor or view.height % factor:
        raise ValueError(f"cannot coarsen a {view.width}x{view.height} view by {factor}")
    sizes = {"width": view.width // factor, "height": view.height // factor, "pixel_size_m": view.pixel_size_m * factor}
    if isinstance(view, PerspectiveView):
        sizes["focal_px"] = view.focal_px / factor
    return dataclasses.replace(view, **sizes)


def tilted_view_rotation(roll_rad: float, pitch_rad: float) -> np.ndarray:
    """Top-down rotation tilted about base x (roll) then base y (pitch)."""
    return rotation_x(roll_rad) @ rotation_y(pitch_rad) @ R_BASE_TOPDOWN


def orthographic_view(
    roll_rad: float,
    pitch_rad: float,
    center_base: tuple[float, float, float] = (0.5, 0.0, 0.0),
    standoff_m: float = 0.5,
    width: int = 320,
    height: int = 160,
    pixel_size_m: float = 0.003125,
    depth_range_m: float = 1.0,
) -> OrthographicView:
    """A view whose central ray passes through ``center_base``, ``standoff_m`` after the view plane."""
    R = tilted_view_rotation(roll_rad, pitch_rad)
    t = np.asarray(center_base, dtype=float) - standoff_m * R[:, 2]
    return OrthographicView(
        T_base_view=make_transform(R, t),
        width=width,
        height=height,
        pixel_size_m=pixel_size_m,
        near_m=0.0,
        far_m=depth_range_m,
        roll_rad=roll_rad,
        pitch_rad=pitch_rad,
    )


def perspective_view(
    roll_rad: float,
    pitch_rad: float,
    center_base: tuple[float, float, float] = (0.5, 0.0, 0.0),
    standoff_m: float = 0.5,
    width: int = 320,
    height: int = 160,
    pixel_size_m: float = 0.003125,
    depth_range_m: float = 1.0,
) -> PerspectiveView:
    """The pinhole camera at ``orthographic_view``'s pose, framing the same footprint at ``center_base``."""
    ortho = orthographic_view(roll_rad, pitch_rad, center_base, standoff_m, width, height, pixel_size_m, depth_range_m)
    return PerspectiveView(
        T_base_view=ortho.T_base_view,
        width=width,
        height=height,
        focal_px=standoff_m / pixel_size_m,
        pixel_size_m=pixel_size_m,
        near_m=0.0,
        far_m=depth_range_m,
        roll_rad=roll_rad,
        pitch_rad=pitch_rad,
    )


PROJECTIONS = {"orthographic": orthographic_view, "perspective": perspective_view}


def make_view(projection: str, roll_rad: float, pitch_rad: float, **view_kwargs) -> View:
    """``orthographic_view`` or ``perspective_view`` by name."""
    if projection not in PROJECTIONS:
        raise ValueError(f"projection must be one of {sorted(PROJECTIONS)}, got {projection!r}")
    return PROJECTIONS[projection](roll_rad, pitch_rad, **view_kwargs)


def view_grid(
    k: int = 11, max_tilt_rad: float = np.pi / 4, projection: str = "orthographic", **view_kwargs
) -> list[View]:
    """k x k grid of roll/pitch in [-max_tilt, max_tilt] around top-down (k = 11: the paper's 121).

    Ordered roll-major; the top-down view is at index (k * k) // 2 for odd k.
    """
    if k < 1:
        raise ValueError("k must be >= 1")
    angles = np.linspace(-max_tilt_rad, max_tilt_rad, k) if k > 1 else np.zeros(1)
    return [make_view(projection, float(r), float(p), **view_kwargs) for r in angles for p in angles]
