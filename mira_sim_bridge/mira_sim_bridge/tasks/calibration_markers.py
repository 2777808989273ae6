"""calibration-markers: coloured spheres at known positions, for checking camera geometry.

Not a manipulation task: it is the simulated counterpart of the calibration target a real
cell is checked with. Tests project MARKERS_BASE_M through the camera model and the
reported camera pose and look for each sphere where the projection says.
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from mira_sim_bridge.tasks.base import OraclePoses, Task, TaskEvaluation

MARKER_RADIUS_M = 0.012
# Sphere centres in base_link and their colours (pure, so each is easy to segment).
MARKERS_BASE_M: dict[str, tuple[tuple[float, float, float], tuple[float, float, float, float]]] = {
    "marker_red": ((0.45, 0.10, MARKER_RADIUS_M), (1.0, 0.0, 0.0, 1.0)),
    "marker_green": ((0.60, -0.05, MARKER_RADIUS_M), (0.0, 1.0, 0.0, 1.0)),
    "marker_blue": ((0.50, -0.15, 0.08), (0.0, 0.0, 1.0, 1.0)),
}


class CalibrationMarkers(Task):
    name = "calibration-markers"
    needs_solvable_layout = False

    def build(self, client_id: int, rng: np.random.Generator, distribution: str) -> list[str]:
        del rng, distribution  # the target is fixed by design
        for name, (position, rgba) in MARKERS_BASE_M.items():
            visual = p.createVisualShape(
                p.GEOM_SPHERE, radius=MARKER_RADIUS_M, rgbaColor=rgba, physicsClientId=client_id
            )
            body = p.createMultiBody(
                baseMass=0.0, baseVisualShapeIndex=visual, basePosition=position, physicsClientId=client_id
            )
            self.add_object(name, body, movable=False)
        return list(MARKERS_BASE_M)

    def evaluate(self, client_id: int) -> TaskEvaluation:
        return TaskEvaluation(False, 0.0, 0.0, 0.0, 0.0, "calibration-markers has no goal to reach")

    def oracle(self, client_id: int) -> OraclePoses:
        raise ValueError("calibration-markers has no pick-and-place")
