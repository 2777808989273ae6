"""Default geometry of the kitting cell: tool, camera mount and workspace.

These are the defaults of the nodes' parameters (mira_bringup/config/cell.yaml repeats
them); code that needs the real cell's values takes them as arguments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mira_common.frames import translation

# Wrist camera beside the flange, optical axis along the tool axis: with the camera's roll
# left free this reaches a full 30-view circle over the workspace (shared/SIM_NOTES.md).
DEFAULT_T_FLANGE_CAMERA = translation((0.0, -0.10, 0.0))
# Suction cup: a 10 cm rod along the tool axis; the tip frame is where it touches a part.
SUCTION_CUP_LENGTH_M = 0.10
SUCTION_CUP_RADIUS_M = 0.012
DEFAULT_T_FLANGE_TIP = translation((0.0, 0.0, SUCTION_CUP_LENGTH_M))


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned box in base_link where parts lie, metres. The table top is z = 0."""

    center: tuple[float, float, float] = (0.5, 0.0, 0.0)
    x_range_m: tuple[float, float] = (0.25, 0.75)
    y_range_m: tuple[float, float] = (-0.5, 0.5)
    z_range_m: tuple[float, float] = (0.0, 0.3)
    table_height_m: float = 0.0

    def contains(self, point: np.ndarray, margin_m: float = 0.0) -> bool:
        p = np.asarray(point, dtype=float)
        bounds = (self.x_range_m, self.y_range_m, self.z_range_m)
        return all(lo - margin_m <= v <= hi + margin_m for v, (lo, hi) in zip(p, bounds))


DEFAULT_WORKSPACE = Workspace()
