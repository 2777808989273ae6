"""A fitted scene: renders orthographic views and perspective cameras, RGB and depth.

Empty pixels: where the field's accumulated opacity stays below ``surface_opacity`` (the ray
leaves the box without meeting a surface) ``mask`` is False, ``depth`` is NaN, and ``rgb`` shows
the learnt background seen past the box. The median depth is where the accumulated opacity
reaches that level.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import torch

from mira_common.camera import CameraIntrinsics
from mira_common.views import OrthographicView
from mira_perception.nerf.baked import BakedField
from mira_perception.nerf.field import RadianceField
from mira_perception.nerf.march import box_intervals, cat_outputs, march_rays, orthographic_intervals
from mira_perception.nerf.occupancy import OccupancyGrid
from mira_perception.nerf.rays import RayBundle, orthographic_rays, perspective_rays
from mira_perception.nerf.rendering import RenderOutput


@dataclass
class SceneRender:
    rgb: np.ndarray  # (V, H, W, 3) float32 in [0, 1]
    depth_m: np.ndarray  # (V, H, W) float32; orthographic: along d from the view plane; perspective: z-depth
    mask: np.ndarray  # (V, H, W) bool: a surface was hit (opacity >= the scene's surface_opacity)
    opacity: np.ndarray  # (V, H, W) float32

    def rgb_uint8(self) -> np.ndarray:
        return np.clip(np.round(self.rgb * 255.0), 0, 255).astype(np.uint8)


class Scene:
    def __init__(
        self,
        field: RadianceField,
        occupancy: OccupancyGrid,
        step_per_voxel: float = 1.0,
        surface_opacity: float = 0.5,
        haze_opacity: float = 0.0,
        render_workers: int = 1,
    ) -> None:
        # Rendering marches one voxel per step by default: the median depth is solved inside
        # the crossing step, so a coarser step than training's costs little depth accuracy.
        self.field = field
        self.occupancy = occupancy
        self.step_per_voxel = step_per_voxel
        if not 0.0 < surface_opacity < 1.0:
            raise ValueError(f"surface_opacity must be in (0, 1), got {surface_opacity}")
        self.surface_opacity = surface_opacity
        self._baked: BakedField | None = None  # built on the first render (a few seconds on CPU)
        self._haze_opacity = haze_opacity
        # Ray chunks marched on this many threads at once (CPU): one march keeps ~1.2 of 2 cores
        # busy (its small per-step ops are serial); torch releases the GIL inside its ops.
        if render_workers < 1:
            raise ValueError(f"render_workers must be >= 1, got {render_workers}")
        self.render_workers = render_workers

    @property
    def haze_opacity(self) -> float:
        """Faint cells dropped for rendering (baked.py); setting it rebakes on the next render."""
        return self._haze_opacity

    @haze_opacity.setter
    def haze_opacity(self, value: float) -> None:
        self._haze_opacity = value
        self._baked = None

    def baked(self) -> BakedField:
        if self._baked is None:
            self._baked = BakedField(self.field, self.occupancy, haze_opacity=self.haze_opacity, step_m=self.step_m)
        return self._baked

    def render_occupancy(self) -> OccupancyGrid:
        """The occupancy rendering marches through: the fit's, less the haze (``haze_opacity``)."""
        occupancy = self.baked().occupancy
        return self.occupancy if occupancy is None else occupancy

    @property
    def device(self) -> torch.device:
        return self.field.lo.device

    @property
    def step_m(self) -> float:
        return self.step_per_voxel * self.field.voxel_size_m

    def _render(
        self,
        bundles: list[RayBundle],
        intervals: list[tuple[torch.Tensor, torch.Tensor]] | None,
        height: int,
        width: int,
        depth: str,
        chunk: int,
        step_m: float | None,
    ) -> SceneRender:
        if depth not in ("median", "expected"):
            raise ValueError(f"depth must be 'median' or 'expected', got {depth!r}")
        v = len(bundles)
        if v == 0:
            e = np.zeros((0, height, width), np.float32)
            return SceneRender(np.zeros((0, height, width, 3), np.float32), e, e.astype(bool), e)
        rays = RayBundle.cat(bundles).to(self.device)
        if intervals is None:
            t0, t1 = box_intervals(rays, self.render_occupancy(), self.field)
        else:
            t0, t1 = torch.cat([a for a, _ in intervals]), torch.cat([b for _, b in intervals])
        step = step_m or self.step_m
        baked = self.baked()  # its density is already zero outside occupied cells: no occupancy query

        def march(i: int) -> RenderOutput:
            ends = slice(i, i + chunk)
            return march_rays(baked, None, rays[ends], t0[ends], t1[ends], step, surface_opacity=self.surface_opacity)

        starts = range(0, len(rays), chunk)
        workers = min(self.render_workers, len(starts)) if self.device.type == "cpu" else 1
        if workers > 1:
            with ThreadPoolExecutor(workers, thread_name_prefix="march") as pool:
                outs = list(pool.map(march, starts))  # in order: chunks are independent
        else:
            outs = [march(i) for i in starts]
        out = cat_outputs(outs, self.device)
        d = out.depth_median if depth == "median" else out.depth_expected
        shape = (v, height, width)
        return SceneRender(
            rgb=out.rgb.clamp(0, 1).reshape(*shape, 3).cpu().numpy(),
            depth_m=d.reshape(shape).cpu().numpy(),
            mask=(out.opacity >= self.surface_opacity).reshape(shape).cpu().numpy(),
            opacity=out.opacity.reshape(shape).cpu().numpy(),
        )

    def render_orthographic(
        self, views: list[OrthographicView], depth: str = "median", chunk: int = 262144, step_m: float | None = None
    ) -> SceneRender:
        """Render views of one size together (rays of all views share chunks)."""
        sizes = {(vw.height, vw.width) for vw in views}
        if len(sizes) > 1:
            raise ValueError(f"views must share one image size, got {sorted(sizes)}")
        h, w = sizes.pop() if sizes else (0, 0)
        occupancy = self.render_occupancy()
        cells = occupancy.boundary_centres()
        intervals = [orthographic_intervals(occupancy, vw, cells) for vw in views]
        return self._render([orthographic_rays(vw) for vw in views], intervals, h, w, depth, chunk, step_m)

    def render_perspective(
        self,
        T_base_camera: np.ndarray,
        intrinsics: CameraIntrinsics,
        near_m: float = 0.02,
        far_m: float = 5.0,
        depth: str = "median",
        chunk: int = 262144,
        step_m: float | None = None,
    ) -> SceneRender:
        """Render (V, 4, 4) (or one 4x4) camera poses with shared intrinsics; depth is z-depth."""
        T = np.asarray(T_base_camera, dtype=float).reshape(-1, 4, 4)
        bundles = [perspective_rays(t, intrinsics, near_m, far_m) for t in T]
        return self._render(bundles, None, intrinsics.height, intrinsics.width, depth, chunk, step_m)
