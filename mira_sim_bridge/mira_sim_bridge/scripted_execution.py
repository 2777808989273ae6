"""In-process execution of suction-primitive waypoints in a SimCell (the oracle's hands, for tests
and data generation; the ROS executor does the same through the driver interfaces)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mira_common.frames import make_transform, rotation_about_axis
from mira_common.suction_primitive import SuctionPrimitiveConfig, Waypoint, plan_suction_primitive
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model
from mira_sim_bridge.cell import SimCell
from mira_sim_bridge.tasks import TaskEvaluation


@dataclass(frozen=True)
class ExecutionConfig:
    joint_speed_rad_s: float = 1.0  # largest joint's speed in joint-space moves
    linear_speed_m_s: float = 0.10  # tip speed in straight-line moves
    contact_speed_m_s: float = 0.04  # tip speed in until-contact moves
    press_after_contact_m: float = 0.001  # keep going this far once the cup touches
    settle_steps: int = 24  # after each waypoint
    suction_steps: int = 24  # after switching suction
    final_settle_s: float = 0.5


# Wrist and shoulder variants of home, tried when a joint-space move's IK fails from nearer seeds.
_SEED_OFFSETS = [
    np.array(v)
    for v in (
        (0.0, 0.0, 0.0, 0.0, 0.0, np.pi),
        (0.0, 0.0, 0.0, 0.0, 0.0, -np.pi),
        (0.0, 0.0, 0.0, -0.8, 0.0, 0.0),
        (0.0, 0.0, 0.0, 0.8, 0.0, 0.0),
        (0.0, 0.3, -0.5, 0.0, 0.8, 0.0),
        (0.0, 0.3, -0.5, 0.0, -0.8, 0.0),
        (0.6, 0.0, 0.0, 0.0, 0.0, 0.0),
        (-0.6, 0.0, 0.0, 0.0, 0.0, 0.0),
    )
]


@dataclass(frozen=True)
class ExecutionResult:
    success: bool
    message: str
    waypoints_done: int
    steps: int


def _interpolate_pose(T0: np.ndarray, T1: np.ndarray, s: float) -> np.ndarray:
    R_rel = T0[:3, :3].T @ T1[:3, :3]
    angle = float(np.arccos(np.clip((np.trace(R_rel) - 1.0) / 2.0, -1.0, 1.0)))
    R = T0[:3, :3]
    if angle > 1e-9:
        axis = np.array([R_rel[2, 1] - R_rel[1, 2], R_rel[0, 2] - R_rel[2, 0], R_rel[1, 0] - R_rel[0, 1]])
        if np.linalg.norm(axis) < 1e-9:  # a half turn: any perpendicular axis of the symmetric part
            axis = np.linalg.eigh(R_rel + np.eye(3))[1][:, -1]
        R = T0[:3, :3] @ rotation_about_axis(axis, s * angle)
    return make_transform(R, (1.0 - s) * T0[:3, 3] + s * T1[:3, 3])


class WaypointExecutor:
    def __init__(self, cell: SimCell, model: UR5Model | None = None, config: ExecutionConfig | None = None) -> None:
        self.cell = cell
        self.model = model or UR5Model()
        self.config = config or ExecutionConfig()

    def _ik(self, T_base_tip: np.ndarray, q_seed: np.ndarray, extra_seeds: bool = False) -> np.ndarray | None:
        """IK from the seed, then (for joint moves) from home and wrist variants of home; among the
        solutions the one nearest the seed wins."""
        seeds = [q_seed, HOME_JOINT_POSITIONS]
        if extra_seeds:
            seeds += [HOME_JOINT_POSITIONS + offset for offset in _SEED_OFFSETS]
        best = None
        for seed in seeds:
            solution = self.model.solve_ik(T_base_tip, seed, T_flange_frame=self.cell.config.T_flange_tip)
            if solution.success:
                q = solution.q
                if best is None or np.abs(q - q_seed).max() < np.abs(best - q_seed).max():
                    best = q
                if not extra_seeds:
                    break
        return best

    def _joint_move(self, q_goal: np.ndarray) -> None:
        cell, hz = self.cell, self.cell.config.physics_hz
        q0 = cell.joint_targets()
        delta = q_goal - q0
        duration = max(np.max(np.abs(delta)) / self.config.joint_speed_rad_s, 1.0 / hz)
        n = int(np.ceil(duration * hz))
        for i in range(1, n + 1):
            # Smoothstep timing: zero velocity at both ends.
            s = i / n
            blend, blend_rate = 3 * s**2 - 2 * s**3, (6 * s - 6 * s**2) / duration
            cell.set_joint_targets(q0 + blend * delta, blend_rate * delta)
            cell.step()
        cell.set_joint_targets(q_goal)

    def _linear_move(self, T_goal: np.ndarray, until_contact: bool) -> str | None:
        """Straight tip path by IK at every physics step. Returns an error message or None."""
        cell, hz = self.cell, self.cell.config.physics_hz
        T0 = self.model.fk(cell.joint_targets(), cell.config.T_flange_tip)
        distance = float(np.linalg.norm(T_goal[:3, 3] - T0[:3, 3]))
        speed = self.config.contact_speed_m_s if until_contact else self.config.linear_speed_m_s
        n = max(1, int(np.ceil(distance / speed * hz)))
        q = cell.joint_targets()
        press_steps = int(np.ceil(self.config.press_after_contact_m / speed * hz))
        contact_at = None
        for i in range(1, n + 1):
            q_next = self._ik(_interpolate_pose(T0, T_goal, i / n), q)
            if q_next is None:
                return f"no IK on the straight path at {i}/{n}"
            cell.set_joint_targets(q_next, (q_next - q) * hz)
            q = q_next
            cell.step()
            if until_contact and contact_at is None and cell.cup_in_contact():
                contact_at = i
            if contact_at is not None and i >= contact_at + press_steps:
                break
        cell.set_joint_targets(q)
        if until_contact and contact_at is None:
            return "descended to the end of the overtravel without touching anything"
        return None

    def feasible(self, waypoints: list[Waypoint], max_joint_jump_rad: float = 2.5) -> bool:
        """Whether every waypoint has an IK solution chained from the current targets, with the
        upper arm above the shoulder (no reaching under the table) and no huge joint-space jumps."""
        q = self.cell.joint_targets()
        for waypoint in waypoints:
            q_next = self._ik(waypoint.T_base_tip, q, extra_seeds=not (waypoint.linear or waypoint.until_contact))
            if q_next is None or not (-np.pi < q_next[1] < 0.0):
                return False
            if np.abs(q_next - q).max() > max_joint_jump_rad:
                return False
            q = q_next
        return True

    def execute(self, waypoints: list[Waypoint]) -> ExecutionResult:
        cell, cfg = self.cell, self.config
        start_steps = cell.step_count
        for k, waypoint in enumerate(waypoints):
            if waypoint.linear or waypoint.until_contact:
                error = self._linear_move(waypoint.T_base_tip, waypoint.until_contact)
                if error:
                    return ExecutionResult(False, f"{waypoint.name}: {error}", k, cell.step_count - start_steps)
            else:
                q_goal = self._ik(waypoint.T_base_tip, cell.joint_targets(), extra_seeds=True)
                if q_goal is None:
                    return ExecutionResult(False, f"{waypoint.name}: no IK solution", k, cell.step_count - start_steps)
                self._joint_move(q_goal)
            cell.step(cfg.settle_steps)
            if waypoint.suction is not None:
                cell.set_suction(waypoint.suction)
                cell.step(cfg.suction_steps)
                if waypoint.suction and cell.grasped_object() is None:
                    message = f"{waypoint.name}: suction on but nothing gripped"
                    return ExecutionResult(False, message, k, cell.step_count - start_steps)
        return ExecutionResult(True, "all waypoints done", len(waypoints), cell.step_count - start_steps)


@dataclass(frozen=True)
class OracleEpisode:
    execution: ExecutionResult
    evaluation: TaskEvaluation
    wall_time_s: float
    sim_time_s: float


def run_oracle_episode(
    cell: SimCell,
    executor: WaypointExecutor | None = None,
    primitive: SuctionPrimitiveConfig | None = None,
    max_candidates: int = 16,
) -> OracleEpisode:
    """Plan the oracle's pick and place for the loaded task, execute it, let it settle, judge it."""
    executor = executor or WaypointExecutor(cell)
    start_wall, start_sim = time.perf_counter(), cell.time_s
    # The first candidate (grasp roll / goal symmetry) whose waypoints are all comfortably reachable.
    candidates = cell.oracle_candidates()
    plans = (
        plan_suction_primitive(c.T_base_tip_pick, c.T_base_tip_place, primitive) for c in candidates[:max_candidates]
    )
    plan = next((waypoints for waypoints in plans if executor.feasible(waypoints)), None)
    if plan is None:
        plan = plan_suction_primitive(candidates[0].T_base_tip_pick, candidates[0].T_base_tip_place, primitive)
    result = executor.execute(plan)
    cell.step(round(executor.config.final_settle_s * cell.config.physics_hz))
    evaluation = cell.evaluate()
    return OracleEpisode(result, evaluation, time.perf_counter() - start_wall, cell.time_s - start_sim)
