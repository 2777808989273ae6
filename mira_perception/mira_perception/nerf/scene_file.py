"""A fitted scene on disk: the field's weights, its occupancy and render settings in one file.

Reloading a fit renders exactly what the fit in memory rendered (same tensors, same baking), so
benchmarks can run new policies on the NeRF fits earlier ones acted on, and an operator can keep
the scene a pick was chosen in. A file is a ``torch.save`` dict of tensors and plain values
(``weights_only`` loading: nothing in it is executed), written atomically.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import torch

from mira_common.atomic_file import atomic_write
from mira_perception.nerf.field import FieldConfig, RadianceField
from mira_perception.nerf.occupancy import OccupancyGrid
from mira_perception.nerf.rays import Box
from mira_perception.nerf.scene import Scene

FORMAT = "mira-scene/1"


@dataclass
class SavedScene:
    scene: Scene
    info: dict = field(default_factory=dict)  # what the writer recorded (fit statistics, ids)


def _config_from_dict(values: dict) -> FieldConfig:
    values = dict(values)
    box = values.pop("box")
    values["env_map_size"] = tuple(values["env_map_size"])
    return FieldConfig(box=Box(tuple(box["lo"]), tuple(box["hi"])), **values)


def save_scene(scene: Scene, path: str | Path, info: dict | None = None) -> Path:
    """Write ``scene`` (and ``info``, plain JSON-like values) to ``path``; never half-written."""
    path = Path(path)
    f = scene.field
    grid = scene.occupancy
    payload = {
        "format": FORMAT,
        "field_config": dataclasses.asdict(f.config),  # plain dicts, tuples and numbers
        "voxel_size_m": f.voxel_size_m,
        "density_scale": f.density_scale,
        "field_state": {k: v.detach().cpu() for k, v in f.state_dict().items()},
        "occupancy_cell_m": grid.cell_size_m,
        "occupancy_shape": list(grid.shape),
        "occupied": grid.occupied.cpu(),
        "step_per_voxel": scene.step_per_voxel,
        "surface_opacity": scene.surface_opacity,
        "haze_opacity": scene.haze_opacity,
        "render_workers": scene.render_workers,
        "info": dict(info or {}),
    }
    with atomic_write(path) as out:
        torch.save(payload, out)
    return path


def load_scene(path: str | Path, device: torch.device | str | None = None) -> SavedScene:
    """Read a scene written by ``save_scene``; ValueError if the file is not one."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no scene file at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file: say so instead of a pickle trace
        raise ValueError(f"{path} is not a readable scene file: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path} is not a {FORMAT} file")
    device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    config = _config_from_dict(payload["field_config"])
    # The field is rebuilt at its final resolution; density_scale stays the coarsest voxel's.
    field_model = RadianceField(config, payload["voxel_size_m"])
    field_model.density_scale = float(payload["density_scale"])
    field_model.load_state_dict(payload["field_state"])
    field_model.to(device).eval()
    grid = OccupancyGrid(config.box, float(payload["occupancy_cell_m"]), device)
    if list(grid.shape) != list(payload["occupancy_shape"]):
        raise ValueError(f"{path}: occupancy grid {payload['occupancy_shape']} does not rebuild (got {grid.shape})")
    grid = grid.with_occupied(payload["occupied"])
    scene = Scene(
        field_model,
        grid,
        step_per_voxel=payload["step_per_voxel"],
        surface_opacity=payload["surface_opacity"],
        haze_opacity=payload["haze_opacity"],
        render_workers=payload["render_workers"],
    )
    return SavedScene(scene, payload["info"])
