"""The tool axis from the rendered surface: a plane fitted to the NeRF depth of every view around the chosen point.

Not in the paper, which takes the tool's orientation from the chosen view alone: an 11 x 11 grid
over +-45 deg is 9 deg apart, and on held-out layouts the chosen pick view was 14 deg off the
part's face (median, `bench/surface_axis.py`). The depth of all V views, unprojected around the
chosen 3D point, shows that face from many directions; a plane fitted to it (RANSAC, then least
squares on its inliers) gives the face normal, and the tool is turned by the smallest rotation
that puts its z on that normal (position and the in-plane turn kept). A normal further than
``max_correction_rad`` from the view's axis, or too few points, leaves the view's pose: the view
choice is then trusted over a fit that likely caught another surface.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mira_common.frames import rotation_about_axis
from mira_common.views import View


@dataclass(frozen=True)
class SurfaceAxisConfig:
    pick: bool = True
    place: bool = True
    pick_radius_m: float = 0.02  # within one 30 mm square of the block's top
    place_radius_m: float = 0.05  # the fixture's top around the 33 mm slot
    pick_inlier_m: float = 0.004
    place_inlier_m: float = 0.005
    trials: int = 200
    min_points: int = 30
    max_correction_rad: float = math.radians(30.0)
    seed: int = 0  # RANSAC's samples: the same views give the same answer


def surface_points_near(
    depth_m: np.ndarray, views: Sequence[View], point_base: np.ndarray, radius_m: float
) -> np.ndarray:
    """(N, 3) base_link points of every view's rendered surface within ``radius_m`` of ``point_base``."""
    chunks = []
    for depth, view in zip(depth_m, views):
        u0, v0, _ = view.point_to_pixel(point_base)
        if not (math.isfinite(u0) and math.isfinite(v0)):
            continue
        r = math.ceil(radius_m / view.pixel_size_m) + 2  # a tilted plane projects within its radius
        h, w = depth.shape
        v_lo, v_hi = min(max(round(v0) - r, 0), h), min(max(round(v0) + r + 1, 0), h)
        u_lo, u_hi = min(max(round(u0) - r, 0), w), min(max(round(u0) + r + 1, 0), w)
        window = depth[v_lo:v_hi, u_lo:u_hi]
        finite = np.isfinite(window)
        if not finite.any():
            continue
        vv, uu = np.mgrid[v_lo:v_hi, u_lo:u_hi]
        points = view.pixel_to_point(uu[finite], vv[finite], window[finite])
        chunks.append(points[np.linalg.norm(points - point_base, axis=1) <= radius_m])
    return np.concatenate(chunks) if chunks else np.zeros((0, 3))


def _least_squares_normal(points: np.ndarray) -> np.ndarray:
    return np.linalg.svd(points - points.mean(0), full_matrices=False)[2][-1]


def plane_normal(points: np.ndarray, inlier_m: float, trials: int, seed: int = 0) -> np.ndarray:
    """Unit normal (sign arbitrary) of the plane most of ``points`` lie on within ``inlier_m``."""
    if len(points) < 3:
        raise ValueError(f"a plane needs 3 points, got {len(points)}")
    rng = np.random.default_rng(seed)
    best_inliers, best_count = None, -1
    for _ in range(trials):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        normal = np.cross(b - a, c - a)
        norm = np.linalg.norm(normal)
        if norm < 1e-12:
            continue
        inliers = np.abs((points - a) @ (normal / norm)) <= inlier_m
        if inliers.sum() > best_count:
            best_inliers, best_count = inliers, int(inliers.sum())
    if best_inliers is None or best_count < 3:
        return _least_squares_normal(points)
    return _least_squares_normal(points[best_inliers])


def align_tool_axis(T_base_tool: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """``T_base_tool`` turned by the smallest rotation putting its z on the line of ``normal``
    (the direction on the tool's side: the tool keeps approaching into the surface)."""
    z = T_base_tool[:3, 2]
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    if n @ z < 0:
        n = -n
    axis = np.cross(z, n)
    sin, cos = np.linalg.norm(axis), float(np.clip(z @ n, -1.0, 1.0))
    out = T_base_tool.copy()
    if sin > 1e-12:
        out[:3, :3] = rotation_about_axis(axis, math.atan2(sin, cos)) @ T_base_tool[:3, :3]
    return out


def axis_from_surface(
    T_base_tool: np.ndarray,
    depth_m: np.ndarray,
    views: Sequence[View],
    radius_m: float,
    inlier_m: float,
    config: SurfaceAxisConfig,
) -> tuple[np.ndarray, float | None]:
    """(the pose with its z on the fitted surface normal, the correction in rad), or the pose
    unchanged and None when the fit is refused (too few points, a correction over the limit)."""
    points = surface_points_near(depth_m, views, T_base_tool[:3, 3], radius_m)
    if len(points) < config.min_points:
        return T_base_tool, None
    normal = plane_normal(points, inlier_m, config.trials, config.seed)
    correction = math.acos(min(1.0, abs(float(normal @ T_base_tool[:3, 2]))))
    if correction > config.max_correction_rad:
        return T_base_tool, None
    return align_tool_axis(T_base_tool, normal), correction


SURFACE_AXIS_CHOICES = ("none", "pick", "place", "both")


def surface_axis_config(which: str, **overrides) -> SurfaceAxisConfig:
    """The config for one of ``SURFACE_AXIS_CHOICES`` (which answers are turned onto the surface)."""
    if which not in SURFACE_AXIS_CHOICES:
        raise ValueError(f"surface axis must be one of {SURFACE_AXIS_CHOICES}, got {which!r}")
    return SurfaceAxisConfig(pick=which in ("pick", "both"), place=which in ("place", "both"), **overrides)
