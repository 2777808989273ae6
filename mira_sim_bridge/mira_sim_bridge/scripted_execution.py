"""In-process execution of suction-primitive waypoints in a SimCell (the oracle's hands, for tests,
data generation and the oracle's trial runs; the ROS executor does the same through the driver).

Both executors get their joint paths from ``mira_common.primitive_planning``; this one only times
them: smoothstep joint-space moves, straight-line paths followed knot to knot at a tip speed, and
descents with suction on that stop as soon as the cup grips (as a vacuum gripper's seal sensor
tells the ROS executor).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mira_common.primitive_planning import (
    PrimitiveJointPlan,
    PrimitivePlanner,
    PrimitivePlanningConfig,
    PrimitivePlanningError,
)
from mira_common.suction_primitive import (
    SuctionPrimitiveConfig,
    Waypoint,
    cup_turned_primitives,
    plan_suction_primitive,
)
from mira_common.ur5 import UR5Model
from mira_sim_bridge.tasks import OraclePoses, TaskEvaluation

if TYPE_CHECKING:
    from mira_sim_bridge.cell import SimCell


@dataclass(frozen=True)
class ExecutionConfig:
    joint_speed_rad_s: float = 1.0  # largest joint's speed in joint-space moves
    linear_speed_m_s: float = 0.10  # tip speed in straight-line moves
    contact_speed_m_s: float = 0.04  # tip speed in until-contact moves
    press_after_contact_m: float = 0.001  # contact moves without suction: keep going this far once touching
    settle_steps: int = 24  # after each waypoint
    suction_steps: int = 24  # after switching suction
    final_settle_s: float = 0.5
    # Stop, part held, when the arm cannot reach a move's end (a part pressed against the slot's
    # wall), as the ROS executor's arm client does. Off for the oracle: its trial runs choose the
    # layouts a seed names, which must not change.
    stop_when_blocked: bool = False
    reach_tolerance_rad: float = 1e-3  # the arm client's position tolerance
    reach_timeout_s: float = 3.0  # its settle timeout after a move's duration


@dataclass(frozen=True)
class ExecutionResult:
    success: bool
    message: str
    waypoints_done: int
    steps: int
    alternative: int = -1  # which of execute_first's alternatives ran (-1: none)


class WaypointExecutor:
    def __init__(
        self,
        cell: SimCell,
        model: UR5Model | None = None,
        config: ExecutionConfig | None = None,
        planning: PrimitivePlanningConfig | None = None,
    ) -> None:
        self.cell = cell
        self.model = model or UR5Model()
        self.config = config or ExecutionConfig()
        self.planner = PrimitivePlanner(self.model, cell.config.T_flange_tip, planning)

    def _ik(self, T_base_tip: np.ndarray, q_seed: np.ndarray) -> np.ndarray | None:
        """The planner's multi-seed IK for a joint-space goal (None when there is no sane solution)."""
        return self.planner.solve_joint_goal(T_base_tip, q_seed)[0]

    def plan(self, waypoints: list[Waypoint]) -> PrimitiveJointPlan:
        """Joint paths from the arm's current targets; raises PrimitivePlanningError."""
        return self.planner.solve(waypoints, self.cell.joint_targets())

    def feasible(self, waypoints: list[Waypoint]) -> bool:
        try:
            self.plan(waypoints)
        except PrimitivePlanningError:
            return False
        return True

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

    def _path_move(self, path: np.ndarray, length_m: float, waypoint: Waypoint) -> str | None:
        """Follow the straight-line joint path knot to knot at constant tip speed. Descents stop on
        grip (suction on) or shortly after contact. Returns an error message or None."""
        cell, cfg, hz = self.cell, self.config, self.cell.config.physics_hz
        until_contact = waypoint.until_contact
        gripping = until_contact and waypoint.suction is True
        if gripping:
            cell.set_suction(True)
        speed = cfg.contact_speed_m_s if until_contact else cfg.linear_speed_m_s
        knots = np.vstack([cell.joint_targets(), path])
        n = max(1, int(np.ceil(length_m / speed * hz)))
        press_steps = int(np.ceil(cfg.press_after_contact_m / speed * hz))
        segments = len(knots) - 1
        q_prev, contact_at = knots[0], None
        for i in range(1, n + 1):
            x = i / n * segments
            k = min(int(x), segments - 1)
            q = knots[k] + (x - k) * (knots[k + 1] - knots[k])
            cell.set_joint_targets(q, (q - q_prev) * hz)
            q_prev = q
            cell.step()
            if gripping and cell.grasped_object() is not None:
                break
            if until_contact and not gripping:
                if contact_at is None and cell.cup_in_contact():
                    contact_at = i
                if contact_at is not None and i >= contact_at + press_steps:
                    break
        cell.set_joint_targets(q_prev)
        if gripping and cell.grasped_object() is None:
            touched = "touched something but did not grip" if cell.cup_in_contact() else "touched nothing"
            return f"descended to the end of the overtravel: {touched}"
        if until_contact and not gripping and contact_at is None:
            return "descended to the end of the overtravel without touching anything"
        return None

    def _reached(self) -> bool:
        """Whether the arm comes within the reach tolerance of its targets within the reach timeout."""
        cell, cfg = self.cell, self.config
        for _ in range(round(cfg.reach_timeout_s * cell.config.physics_hz)):
            if np.abs(cell.joint_positions() - cell.joint_targets()).max() < cfg.reach_tolerance_rad:
                return True
            cell.step()
        return False

    def execute_plan(
        self, plan: PrimitiveJointPlan, on_waypoint: Callable[[int, Waypoint], None] | None = None
    ) -> ExecutionResult:
        """Move through the plan; ``on_waypoint(k, waypoint)`` after each waypoint is done (suction
        switched and settled), for tracing where a part goes."""
        cell, cfg = self.cell, self.config
        start_steps = cell.step_count
        T_prev = self.model.fk(plan.q_start, cell.config.T_flange_tip)
        for k, (waypoint, path) in enumerate(zip(plan.waypoints, plan.paths)):
            if waypoint.linear or waypoint.until_contact:
                length = float(np.linalg.norm(waypoint.T_base_tip[:3, 3] - T_prev[:3, 3]))
                error = self._path_move(path, length, waypoint)
                if error:
                    return ExecutionResult(False, f"{waypoint.name}: {error}", k, cell.step_count - start_steps)
            else:
                self._joint_move(path[-1])
            T_prev = waypoint.T_base_tip
            cell.step(cfg.settle_steps)
            if cfg.stop_when_blocked and not waypoint.until_contact and not self._reached():
                error = float(np.abs(cell.joint_positions() - cell.joint_targets()).max())
                held = "; part still held" if cell.grasped_object() is not None else ""
                message = f"{waypoint.name}: target not reached within {cfg.reach_timeout_s:.1f} s (error {error:.4f} rad){held}"
                return ExecutionResult(False, message, k, cell.step_count - start_steps)
            if waypoint.suction is not None:
                cell.set_suction(waypoint.suction)
                cell.step(cfg.suction_steps)
                if waypoint.suction and cell.grasped_object() is None:
                    message = f"{waypoint.name}: suction on but nothing gripped"
                    return ExecutionResult(False, message, k, cell.step_count - start_steps)
            if on_waypoint is not None:
                on_waypoint(k, waypoint)
        return ExecutionResult(True, "all waypoints done", len(plan.waypoints), cell.step_count - start_steps)

    def execute(
        self, waypoints: list[Waypoint], on_waypoint: Callable[[int, Waypoint], None] | None = None
    ) -> ExecutionResult:
        """Plan from the current targets (refusing the whole primitive if any of it fails), then move."""
        return self.execute_first([waypoints], on_waypoint)

    def execute_first(
        self, alternatives: Sequence[list[Waypoint]], on_waypoint: Callable[[int, Waypoint], None] | None = None
    ) -> ExecutionResult:
        """Plan the first of ``alternatives`` that can be executed from the current targets, then
        move (as the graph's SuctionPrimitiveRunner.run_first does)."""
        try:
            index, plan = self.planner.solve_first(alternatives, self.cell.joint_targets())
        except PrimitivePlanningError as exc:
            return ExecutionResult(False, f"refused before motion: {exc}", 0, 0)
        return dataclasses.replace(self.execute_plan(plan, on_waypoint), alternative=index)


@dataclass(frozen=True)
class ScriptedEpisode:
    """One pick-and-place executed in the cell and judged by the task."""

    execution: ExecutionResult
    evaluation: TaskEvaluation
    wall_time_s: float
    sim_time_s: float

    @property
    def picked(self) -> bool:
        """The cup gripped a part (waypoint 1 is the pick: a run that failed after it had gripped)."""
        return bool(self.execution.success or self.execution.waypoints_done > 1)

    @property
    def success(self) -> bool:
        return bool(self.execution.success and self.evaluation.success)

    @property
    def message(self) -> str:
        """Why the run stopped where execution failed, else the task's verdict."""
        return self.evaluation.message if self.execution.success else self.execution.message


@dataclass(frozen=True)
class VerifiedOracle:
    """The oracle's answer and how it was checked."""

    poses: OraclePoses
    candidate_index: int  # in the task's ranked candidates
    candidates_planned: int  # how many were planned
    trials: int  # how many were executed in a trial run
    verified: bool  # planned feasible and (with trials) solved the task in a trial run
    message: str
    wall_time_s: float


def run_pick_and_place(
    cell: SimCell,
    T_base_tip_pick: np.ndarray,
    T_base_tip_place: np.ndarray,
    executor: WaypointExecutor | None = None,
    primitive: SuctionPrimitiveConfig | None = None,
    on_waypoint: Callable[[int, Waypoint], None] | None = None,
) -> ScriptedEpisode:
    """Execute the suction primitive between these tip poses from the present state, let it settle, judge it."""
    executor = executor or WaypointExecutor(cell)
    start_wall, start_sim = time.perf_counter(), cell.time_s
    result = executor.execute_first(cup_turned_primitives(T_base_tip_pick, T_base_tip_place, primitive), on_waypoint)
    cell.step(round(executor.config.final_settle_s * cell.config.physics_hz))
    evaluation = cell.evaluate()
    return ScriptedEpisode(result, evaluation, time.perf_counter() - start_wall, cell.time_s - start_sim)


def run_oracle_episode(
    cell: SimCell,
    executor: WaypointExecutor | None = None,
    primitive: SuctionPrimitiveConfig | None = None,
    max_candidates: int = 24,
    max_trials: int = 4,
) -> ScriptedEpisode:
    """Ask verify_oracle for the pick and place, then run_pick_and_place them."""
    executor = executor or WaypointExecutor(cell)
    start_wall, start_sim = time.perf_counter(), cell.time_s
    oracle = verify_oracle(cell, executor, primitive, max_candidates, max_trials)
    run = run_pick_and_place(cell, oracle.poses.T_base_tip_pick, oracle.poses.T_base_tip_place, executor, primitive)
    return dataclasses.replace(run, wall_time_s=time.perf_counter() - start_wall, sim_time_s=cell.time_s - start_sim)


def verify_oracle(
    cell: SimCell,
    executor: WaypointExecutor | None = None,
    primitive: SuctionPrimitiveConfig | None = None,
    max_candidates: int = 24,
    max_trials: int = 4,
    max_wall_s: float = 4.0,
) -> VerifiedOracle:
    """The first of the task's ranked candidates that the shared planner can execute from the arm's
    present configuration and that (up to ``max_trials`` trial runs, 0 for none) solves the task when
    executed in the simulator from the present state; the scene is restored after every trial.
    Stops trying after ``max_wall_s`` (the service answers within seconds). Falls back to the first
    plannable candidate, then to the first candidate, unverified."""
    executor = executor or WaypointExecutor(cell)
    start = time.perf_counter()
    candidates = cell.oracle_candidates()
    trial_allowed = max_trials > 0 and cell.grasped_object() is None
    first_plannable, planned, trials, last_failure = None, 0, 0, ""
    for index, candidate in enumerate(candidates[:max_candidates]):
        if time.perf_counter() - start > max_wall_s:
            last_failure = f"out of time after {planned} candidates; {last_failure}"
            break
        # Unturned on purpose: the oracle's answer (and so every demonstration) is a candidate the
        # plain primitive can execute, as it was before executors tried cup turns.
        waypoints = plan_suction_primitive(candidate.T_base_tip_pick, candidate.T_base_tip_place, primitive)
        planned += 1
        try:
            plan = executor.planner.solve(waypoints, cell.joint_positions())
        except PrimitivePlanningError as exc:
            last_failure = f"candidate {index}: {exc}"
            continue
        if first_plannable is None:
            first_plannable = index
        if not trial_allowed:
            break
        if trials >= max_trials:
            break
        trials += 1
        outcome = cell.trial(lambda plan=plan: _trial_episode(cell, executor, plan))
        if outcome.success:
            message = f"candidate {index} of {len(candidates)}: solved the task in trial {trials}"
            return VerifiedOracle(candidate, index, planned, trials, True, message, time.perf_counter() - start)
        last_failure = f"candidate {index}: trial failed: {outcome.message}"
    if first_plannable is not None:
        verified = not trial_allowed
        why = "plannable (no trial: a part is held)" if verified else f"plannable, no trial solved it ({last_failure})"
        message = f"candidate {first_plannable} of {len(candidates)}: {why}"
        return VerifiedOracle(
            candidates[first_plannable],
            first_plannable,
            planned,
            trials,
            verified,
            message,
            time.perf_counter() - start,
        )
    message = f"no candidate is plannable from the present configuration ({last_failure}); the first given unchecked"
    return VerifiedOracle(candidates[0], 0, planned, trials, False, message, time.perf_counter() - start)


def _trial_episode(cell: SimCell, executor: WaypointExecutor, plan: PrimitiveJointPlan) -> TaskEvaluation:
    result = executor.execute_plan(plan)
    cell.step(round(executor.config.final_settle_s * cell.config.physics_hz))
    evaluation = cell.evaluate()
    if not result.success:
        return dataclasses.replace(evaluation, success=False, message=f"{result.message}; {evaluation.message}")
    return evaluation
