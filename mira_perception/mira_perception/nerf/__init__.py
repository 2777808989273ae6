"""NeRF scene representation for a bounded tabletop workspace (pure torch, CPU or CUDA)."""

from mira_perception.nerf.field import FieldConfig, RadianceField
from mira_perception.nerf.occupancy import OccupancyGrid
from mira_perception.nerf.rays import Box, RayBundle, intersect_box, orthographic_rays, perspective_rays
from mira_perception.nerf.scene import Scene, SceneRender
from mira_perception.nerf.trainer import FitConfig, FitStats, fit_scene

__all__ = [
    "Box",
    "FieldConfig",
    "FitConfig",
    "FitStats",
    "OccupancyGrid",
    "RadianceField",
    "RayBundle",
    "Scene",
    "SceneRender",
    "fit_scene",
    "intersect_box",
    "orthographic_rays",
    "perspective_rays",
]
