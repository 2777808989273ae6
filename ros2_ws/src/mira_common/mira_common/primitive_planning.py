"""Suction-primitive waypoints -> joint paths (pure NumPy + the UR5 model; no ROS, no simulator).

One planner for every executor (the in-process sim executor and the topic-level runner), so a
plan that the sim's oracle checked is the plan the graph executes. Joint-space waypoints get a
multi-seed IK whose solution nearest the previous configuration wins; straight-line waypoints
get dense IK along the tip line, each point seeded from the last. Every configuration must keep
the upper arm above the shoulder, the elbow up, the shoulder pan facing the wrist, and every
link origin over the table; joint-space moves must not swing a joint too far, straight moves
must not flip an IK branch. The whole primitive is solved before anything moves.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mira_common.frames import make_transform, rotation_about_axis
from mira_common.suction_primitive import Waypoint
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model

# Wrist and shoulder variants of home: extra IK seeds for joint-space moves.
DEFAULT_SEED_OFFSETS: tuple[tuple[float, ...], ...] = (
    (0.0, 0.0, 0.0, 0.0, 0.0, np.pi),
    (0.0, 0.0, 0.0, 0.0, 0.0, -np.pi),
    (0.0, 0.0, 0.0, -0.8, 0.0, 0.0),
    (0.0, 0.0, 0.0, 0.8, 0.0, 0.0),
    (0.0, 0.3, -0.5, 0.0, 0.8, 0.0),
    (0.0, 0.3, -0.5, 0.0, -0.8, 0.0),
    (0.6, 0.0, 0.0, 0.0, 0.0, 0.0),
    (-0.6, 0.0, 0.0, 0.0, 0.0, 0.0),
)
# UR5 shoulder offset: the wrist's line of reach passes this far beside the base axis.
SHOULDER_OFFSET_M = 0.109


@dataclass(frozen=True)
class PrimitivePlanningConfig:
    line_step_m: float = 0.01  # straight tip lines are IK'd at this spacing
    line_step_rad: float = 0.05  # ... and at most this much tip rotation per step
    max_line_joint_step_rad: float = 0.3  # more between neighbouring line points is an IK branch change
    # The largest change of each joint in one joint-space move: the arm joints must not swing
    # the arm round; a wrist may turn half a turn (re-orienting a part by up to pi in yaw).
    max_joint_move_rad: tuple[float, ...] = (2.5, 2.5, 2.5, 3.3, 3.3, 3.3)
    min_link_height_m: float = 0.03  # every moving link origin (upper arm on) above the table
    max_pan_error_rad: float = 1.2  # shoulder pan within this of facing the wrist
    joint_move_samples: int = 8  # configurations checked along each joint-space move
    extra_seed_iterations: int = 120  # IK iterations for the extra seeds (an unreachable pose burns them all)
    seed_offsets: tuple[tuple[float, ...], ...] = field(default=DEFAULT_SEED_OFFSETS)


@dataclass(frozen=True)
class PrimitiveJointPlan:
    """Joint paths for the waypoints: ``paths[k]`` is (N_k, 6), ending at waypoint k. A joint-space
    waypoint has one row (the goal; move there along any smooth joint path); a straight-line one
    has a row per IK point along the tip line (follow them in order)."""

    waypoints: tuple[Waypoint, ...]
    q_start: np.ndarray
    paths: tuple[np.ndarray, ...]

    @property
    def q_end(self) -> np.ndarray:
        return self.paths[-1][-1].copy() if self.paths else self.q_start.copy()


class PrimitivePlanningError(ValueError):
    """The primitive cannot be executed as planned; ``waypoint`` names where it fails."""

    def __init__(self, waypoint: str, reason: str) -> None:
        super().__init__(f"waypoint '{waypoint}': {reason}")
        self.waypoint = waypoint
        self.reason = reason


def interpolate_pose(T0: np.ndarray, T1: np.ndarray, s: float) -> np.ndarray:
    """Pose a fraction ``s`` of the way from T0 to T1: straight position, shortest-arc rotation."""
    R_rel = T0[:3, :3].T @ T1[:3, :3]
    angle = float(np.arccos(np.clip((np.trace(R_rel) - 1.0) / 2.0, -1.0, 1.0)))
    R = T0[:3, :3]
    if angle > 1e-9:
        axis = np.array([R_rel[2, 1] - R_rel[1, 2], R_rel[0, 2] - R_rel[2, 0], R_rel[1, 0] - R_rel[0, 1]])
        if np.linalg.norm(axis) < 1e-9:  # a half turn: the axis is the symmetric part's eigenvector
            axis = np.linalg.eigh(R_rel + np.eye(3))[1][:, -1]
        R = T0[:3, :3] @ rotation_about_axis(axis, s * angle)
    return make_transform(R, (1.0 - s) * T0[:3, 3] + s * T1[:3, 3])


def straight_line_poses(T_from: np.ndarray, T_to: np.ndarray, step_m: float, step_rad: float) -> list[np.ndarray]:
    """Poses along the tip line from T_from to T_to (excluding T_from, ending exactly at T_to)."""
    distance = float(np.linalg.norm(T_to[:3, 3] - T_from[:3, 3]))
    R_rel = T_from[:3, :3].T @ T_to[:3, :3]
    angle = float(np.arccos(np.clip((np.trace(R_rel) - 1.0) / 2.0, -1.0, 1.0)))
    n = max(1, int(np.ceil(distance / step_m)), int(np.ceil(angle / step_rad)))
    return [interpolate_pose(T_from, T_to, k / n) for k in range(1, n + 1)]


def _wrap(angle: float) -> float:
    return float(np.arctan2(np.sin(angle), np.cos(angle)))


class PrimitivePlanner:
    def __init__(
        self, model: UR5Model, T_flange_tip: np.ndarray, config: PrimitivePlanningConfig | None = None
    ) -> None:
        self.model = model
        self.T_flange_tip = np.asarray(T_flange_tip, dtype=float)
        self.config = config or PrimitivePlanningConfig()
        self._seed_offsets = [np.asarray(v, dtype=float) for v in self.config.seed_offsets]

    def configuration_problem(self, q: np.ndarray) -> str:
        """'' when ``q`` is a sane working configuration, else what is wrong with it."""
        cfg = self.config
        if not self.model.within_limits(q):
            return "outside the joint limits"
        if not -np.pi < q[1] < 0.0:
            return f"upper arm below the shoulder (shoulder_lift {q[1]:.2f} rad)"
        if q[2] <= 0.0:
            return f"elbow down (elbow {q[2]:.2f} rad)"
        low = [(name, z) for name, z in self.model.link_heights(q) if z < cfg.min_link_height_m]
        if low:
            name, z = low[0]
            return f"{name} {z * 1e3:.0f} mm above the table (min {cfg.min_link_height_m * 1e3:.0f} mm)"
        # The arm reaches out towards the wrist, not around over its own head.
        p_flange = self.model.fk(q)[:3, 3]
        r_xy = float(np.hypot(p_flange[0], p_flange[1]))
        if r_xy > SHOULDER_OFFSET_M + 0.02:
            facing = np.arctan2(p_flange[1], p_flange[0]) - np.arcsin(min(1.0, SHOULDER_OFFSET_M / r_xy))
            if abs(_wrap(q[0] - facing)) > cfg.max_pan_error_rad:
                return f"shoulder pan {q[0]:.2f} rad faces away from the wrist ({_wrap(facing):.2f} rad)"
        return ""

    def _ik(self, T_base_tip: np.ndarray, q_seed: np.ndarray, max_iterations: int = 300):
        return self.model.solve_ik(T_base_tip, q_seed, self.T_flange_tip, max_iterations=max_iterations)

    def solve_joint_goal(self, T_base_tip: np.ndarray, q_from: np.ndarray) -> tuple[np.ndarray | None, str]:
        """Multi-seed IK: among the sane solutions, the one nearest ``q_from`` (largest joint change)."""
        cfg = self.config
        seeds = [(q_from, 300), (HOME_JOINT_POSITIONS, 300)]
        seeds += [(HOME_JOINT_POSITIONS + offset, cfg.extra_seed_iterations) for offset in self._seed_offsets]
        best, best_cost, reason = None, np.inf, ""
        for seed, iterations in seeds:
            solution = self._ik(T_base_tip, seed, iterations)
            if not solution.success:
                reason = reason or solution.message
                continue
            # solve_ik wraps towards its seed; compare (and move) from where the arm is.
            q = self.model._wrap_towards(solution.q, q_from)
            problem = self.configuration_problem(q)
            if problem:
                reason = problem
                continue
            swing = np.abs(q - q_from)
            too_far = np.nonzero(swing > np.asarray(cfg.max_joint_move_rad))[0]
            if too_far.size:
                j = int(too_far[0])
                reason = (
                    f"the nearest solution swings joint {j} by {swing[j]:.2f} rad (max {cfg.max_joint_move_rad[j]})"
                )
                continue
            cost = float(swing.max())
            if cost < best_cost:
                best, best_cost = q, cost
        if best is None:
            return None, reason or "no IK solution"
        # The joint-space path there (a straight line in joint space) must stay sane too.
        for s in np.linspace(0.0, 1.0, cfg.joint_move_samples + 2)[1:-1]:
            q_mid = q_from + s * (best - q_from)
            low = [(n, z) for n, z in self.model.link_heights(q_mid) if z < self.config.min_link_height_m]
            tip_z = self.model.fk(q_mid, self.T_flange_tip)[2, 3]
            if low or tip_z < self.config.min_link_height_m:
                what = f"{low[0][0]}" if low else "the tip"
                return None, f"the joint move there dips {what} to the table"
        return best, ""

    def solve_line(self, T_from: np.ndarray, T_to: np.ndarray, q_from: np.ndarray) -> tuple[np.ndarray | None, str]:
        """Dense IK along the straight tip line, each point seeded from the one before."""
        cfg = self.config
        path, q = [], q_from
        for k, T in enumerate(straight_line_poses(T_from, T_to, cfg.line_step_m, cfg.line_step_rad)):
            solution = self._ik(T, q)
            if not solution.success:
                return None, f"no IK on the straight line at {np.round(T[:3, 3], 3).tolist()} m: {solution.message}"
            jump = float(np.abs(solution.q - q).max())
            if jump > cfg.max_line_joint_step_rad:
                return None, f"the straight move needs a large joint flip ({jump:.2f} rad at step {k + 1})"
            problem = self.configuration_problem(solution.q)
            if problem:
                return None, f"on the straight line: {problem}"
            q = solution.q
            path.append(q)
        return np.array(path), ""

    def solve(self, waypoints: list[Waypoint], q_start: np.ndarray) -> PrimitiveJointPlan:
        """Joint paths for every waypoint from ``q_start``; raises PrimitivePlanningError (the first
        waypoint that fails and why) when any part of the primitive cannot be executed."""
        q = np.asarray(q_start, dtype=float).copy()
        T_prev = self.model.fk(q, self.T_flange_tip)
        paths = []
        for waypoint in waypoints:
            if waypoint.linear or waypoint.until_contact:
                path, error = self.solve_line(T_prev, waypoint.T_base_tip, q)
            else:
                goal, error = self.solve_joint_goal(waypoint.T_base_tip, q)
                path = None if goal is None else goal[None, :]
            if path is None:
                where = np.round(waypoint.T_base_tip[:3, 3], 3).tolist()
                raise PrimitivePlanningError(waypoint.name, f"at {where} m: {error}")
            paths.append(path)
            q = path[-1]
            T_prev = waypoint.T_base_tip
        return PrimitiveJointPlan(tuple(waypoints), np.asarray(q_start, dtype=float).copy(), tuple(paths))

    def solve_first(
        self, alternatives: Sequence[list[Waypoint]], q_start: np.ndarray
    ) -> tuple[int, PrimitiveJointPlan]:
        """(index, plan) of the first alternative that can be executed; if none can, the first
        one's PrimitivePlanningError, saying how many more were tried."""
        first_error: PrimitivePlanningError | None = None
        for index, waypoints in enumerate(alternatives):
            try:
                return index, self.solve(waypoints, q_start)
            except PrimitivePlanningError as exc:
                first_error = first_error or exc
        if first_error is None:
            raise ValueError("no primitive to solve")
        if len(alternatives) > 1:
            raise PrimitivePlanningError(
                first_error.waypoint, f"{first_error.reason} (and {len(alternatives) - 1} alternatives refused too)"
            ) from first_error
        raise first_error


def solve_primitive(
    model: UR5Model,
    waypoints: list[Waypoint],
    q_start: np.ndarray,
    T_flange_tip: np.ndarray,
    config: PrimitivePlanningConfig | None = None,
) -> PrimitiveJointPlan:
    """Joint paths for a suction primitive (see PrimitivePlanner.solve)."""
    return PrimitivePlanner(model, T_flange_tip, config).solve(waypoints, q_start)
