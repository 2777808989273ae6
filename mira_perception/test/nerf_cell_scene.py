"""Capture sets of the simulated cell's task scenes, as the capture node takes them (not a test module).

The arm is teleported to each capture pose's IK solution (no motion: the scene is static, and
teleporting renders the same image as settling there) and each image is recorded with the
camera's true pose, for the NeRF bench and tests. Ground truth comes from the same SimCell.
"""

from __future__ import annotations

import numpy as np

from mira_common.capture_set import CaptureSet
from mira_common.frames import look_at_rotation, make_transform
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model
from mira_perception.capture_path import CirclePath, plan_capture
from mira_sim_bridge.cell import SimCell


def ring_targets(path: CirclePath, n: int, phase: float) -> list[np.ndarray]:
    """``n`` T_base_camera targets on ``path``'s circle, the first ``phase`` of a 2 pi / n step after angle 0."""
    c = np.asarray(path.center_m, dtype=float)
    targets = []
    for a in (np.arange(n) + phase) * 2.0 * np.pi / n:
        eye = np.array([c[0] + path.radius_m * np.cos(a), c[1] + path.radius_m * np.sin(a), path.height_m])
        targets.append(make_transform(look_at_rotation(eye, c), eye))
    return targets


def _capture_at(cell: SimCell, joint_positions: list[np.ndarray]) -> CaptureSet:
    images, poses = [], []
    for q in joint_positions:
        cell.reset_joints(q)
        rgb, _ = cell.render_camera()
        images.append(rgb)
        poses.append(cell.true_camera_pose())
    cell.reset_joints(cell.config.initial_joints)
    return CaptureSet(images=images, T_base_camera=np.array(poses), intrinsics=cell.config.intrinsics)


def capture_training_views(cell: SimCell, path: CirclePath | None = None, model: UR5Model | None = None) -> CaptureSet:
    """The capture node's views: its planner's joint solutions for ``path`` (default: the cell's circle)."""
    model = model or UR5Model()
    plan = plan_capture(path or CirclePath(), model, cell.config.T_flange_camera, HOME_JOINT_POSITIONS)
    return _capture_at(cell, list(plan.joint_positions))


def capture_heldout_views(
    cell: SimCell, n: int = 5, path: CirclePath | None = None, model: UR5Model | None = None
) -> CaptureSet:
    """``n`` views on the same circle, each midway between two training views."""
    model = model or UR5Model()
    path = path or CirclePath()
    q, solutions = HOME_JOINT_POSITIONS.copy(), []
    for T in ring_targets(path, n, phase=0.5 * n / path.num_views):
        sol = model.solve_ik(T, q, cell.config.T_flange_camera, free_roll=True)
        if not sol.success:
            raise RuntimeError(f"held-out view unreachable: {sol.message}")
        solutions.append(sol.q)
        q = sol.q
    return _capture_at(cell, solutions)
