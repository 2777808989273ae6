"""Episodes through the running graph, for the benchmarks that score the cell (evaluate, ablation_graph,
soak): the evaluating node and its episode runners, the node processes, and the records.

Importing it has no side effects: the entry point chooses the DDS domain (``bench_common.private_dds_domain``)
before it starts anything.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import os
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import rclpy
import yaml
from rclpy.client import Client
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from mira_bringup.processes import ProcessGroup
from mira_common.action_call import run_action
from mira_common.arm_client import ArmClient
from mira_common.cell_geometry import DEFAULT_T_FLANGE_TIP
from mira_common.cycle_failure import FailureReason
from mira_common.fit_budget import FitBudget
from mira_common.frames import pose_error
from mira_common.node_runner import BackgroundSpinner
from mira_common.ros_conversions import transform_from_msg
from mira_common.service_call import call_service, create_client
from mira_common.suction_primitive import SuctionPrimitiveConfig, cup_turn_deg, cup_turned_primitives
from mira_executor.primitive_runner import SuctionClient, SuctionPrimitiveRunner
from mira_interfaces.action import Capture, FitScene, Kit
from mira_interfaces.srv import EvaluateTask, GetOraclePoses, QueryPick, QueryPlace, ResetTask
from mira_policy.sim_bridge_parameters import sim_bridge_parameters_client, slot_clearance_mm

# Every record before the slot's clearance was recorded was made with the 3 mm slot.
UNRECORDED_SLOT_CLEARANCE_MM = 3.0
# Records before the runner was recorded were made by this script's own runner.
UNRECORDED_RUNNER = "bench"
RUNNERS = ("kit", "bench")
STAGES = ("capture", "fit", "render", "policy", "motion", "total")  # a kit cycle's stage times (s)
# How long an episode waits for its kit cycle (the fit's own guard is 1800 s); a node that dies is
# noticed within seconds (ActionServerGone), so this only ends a cycle that hangs.
KIT_TIMEOUT_S = 3600.0


@dataclasses.dataclass
class PolicyClients:
    """The two services of one policy node."""

    query_pick: Client
    query_place: Client


class Laps:
    """Seconds per stage of an episode, into ``times`` (a record's ``times_s``)."""

    def __init__(self, times: dict) -> None:
        self.times = times
        self.t0 = self.t = time.monotonic()

    def __call__(self, name: str) -> None:
        self.times[name] = round(time.monotonic() - self.t, 2)
        self.t = time.monotonic()

    def total(self) -> None:
        self.times["total"] = round(time.monotonic() - self.t0, 2)


class Evaluator(Node):
    def __init__(self) -> None:
        super().__init__("bench_evaluate")
        self.arm = ArmClient(self, on_demand=True)
        self.suction = SuctionClient(self, on_demand=True)
        self.runner = SuctionPrimitiveRunner(self, self.arm, self.suction, DEFAULT_T_FLANGE_TIP)
        c = functools.partial(create_client, self)
        self.reset = c(ResetTask, "/mira_sim/reset_task")
        self.oracle = c(GetOraclePoses, "/mira_sim/oracle")
        self.evaluate = c(EvaluateTask, "/mira_sim/evaluate")
        self.policy = self.policy_clients("/mira")
        self.bridge_parameters = sim_bridge_parameters_client(self)

    def policy_clients(self, namespace: str) -> PolicyClients:
        """The services of the policy node serving ``<namespace>/query_pick`` and ``.../query_place``."""
        return PolicyClients(
            create_client(self, QueryPick, f"{namespace}/query_pick"),
            create_client(self, QueryPlace, f"{namespace}/query_place"),
        )

    def episode(self, task: str, distribution: str, seed: int, budget: FitBudget, grid_k: int) -> dict:
        """Reset, capture, fit, then pick, place and score (``act``) with the policy node at /mira."""
        record: dict = {"task": task, "distribution": distribution, "seed": seed, "success": False, "runner": "bench"}
        laps = Laps(record.setdefault("times_s", {}))
        scene_id = self.fit_scene(record, laps, budget)
        if scene_id is None:
            return record
        return self.act(record, laps, scene_id, grid_k, self.policy)

    def kit_episode(
        self, task: str, distribution: str, seed: int, budget: FitBudget, grid_k: int, timeout_s: float = KIT_TIMEOUT_S
    ) -> dict:
        """Reset, then one ``/mira/kit`` cycle of the executor node, scored by the simulator
        (TimeoutError when the cycle has not ended after ``timeout_s``: it is cancelled)."""
        record: dict = {"task": task, "distribution": distribution, "seed": seed, "success": False, "runner": "kit"}
        if not self.reset_task(record):
            return record
        oracle = call_service(self.oracle, GetOraclePoses.Request(), 30.0)  # before anything moves
        goal = Kit.Goal(view_grid_size=grid_k, **budget.kit_goal_fields())
        outcome = run_action(self, Kit, "/mira/kit", goal, timeout_s)
        if not outcome.accepted:
            return {
                **record,
                "stage": "kit",
                "failure_reason": FailureReason.NO_ANSWER,
                "message": "/mira/kit refused the goal",
            }
        r = outcome.result
        record.update(
            message=r.message,
            scene_id=r.scene_id,
            fit_iterations=r.fit_iterations,
            fit_psnr_db=round(r.fit_psnr_db, 2),
            max_joint_states_gap_s=round(r.max_joint_states_gap_s, 3),
            times_s={
                "capture": round(r.capture_s, 2),
                "fit": round(r.fit_s, 2),
                "render": round(r.render_s, 2),
                "policy": round(r.policy_s - r.render_s, 2),
                "motion": round(r.motion_s, 2),
                "total": round(r.total_s, 2),
            },
        )
        if r.pick_pose != Kit.Result().pick_pose:  # the policy answered: its poses, for the log and replays
            T_pick, T_place = transform_from_msg(r.pick_pose), transform_from_msg(r.place_pose)
            record["T_base_tip_pick"], record["T_base_tip_place"] = pose_list(T_pick), pose_list(T_place)
            if oracle.success:
                record.update(oracle_errors(T_pick, T_place, oracle))
        if not r.success:
            return {**record, "stage": "kit", "failure_reason": r.failure_reason or FailureReason.NO_ANSWER}
        evaluation = call_service(self.evaluate, EvaluateTask.Request(), 10.0)
        solved = bool(evaluation.success and evaluation.task_succeeded)
        record.update(
            success=solved,
            stage="done",
            failure_reason="" if solved else FailureReason.PLACE_MISSED,
            message=evaluation.message if evaluation.success else f"scoring failed: {evaluation.message}",
            position_error_mm=round(evaluation.position_error_m * 1e3, 2),
            rotation_error_deg=round(float(np.degrees(evaluation.rotation_error_rad)), 2),
        )
        return record

    def reset_task(self, record: dict) -> bool:
        """The record's task, seed and distribution set up again (the same layout for the same seed)."""
        request = ResetTask.Request(task=record["task"], seed=record["seed"], distribution=record["distribution"])
        reset = call_service(self.reset, request, 30.0, 15.0)
        if not reset.success:
            record.update(stage="reset", message=reset.message)
        return reset.success

    def fit_scene(self, record: dict, laps: Laps, budget: FitBudget) -> str | None:
        """Reset the record's scene, capture it and fit the NeRF: the scene id, or None (the record says why)."""
        if not self.reset_task(record):
            return None
        laps("reset")
        capture = run_action(self, Capture, "/mira/capture", Capture.Goal(), 300.0).result
        if capture is None or not capture.success:
            reason = (capture.failure_reason if capture is not None else "") or FailureReason.CAPTURE_FAILED
            record.update(stage="capture", failure_reason=reason, message=getattr(capture, "message", "rejected"))
            return None
        record["max_joint_states_gap_s"] = round(capture.max_joint_states_gap_s, 3)
        laps("capture")
        goal = FitScene.Goal(capture_set=capture.capture_set, **budget.goal_fields())
        fit = run_action(self, FitScene, "/mira/fit_scene", goal, budget.wait_s(600.0)).result
        if fit is None or not fit.success:
            record.update(
                stage="fit", failure_reason=FailureReason.FIT_FAILED, message=getattr(fit, "message", "rejected")
            )
            return None
        record["fit_psnr_db"] = round(fit.final_psnr_db, 2)
        record["fit_iterations"] = fit.iterations
        laps("fit")
        return fit.scene_id

    def act(self, record: dict, laps: Laps, scene_id: str, grid_k: int, policy: PolicyClients) -> dict:
        """Query pick and place of ``policy`` on the fitted scene, run the suction primitive, score it."""
        pick = call_service(policy.query_pick, QueryPick.Request(scene_id=scene_id, view_grid_size=grid_k), 1200.0)
        record["pick"] = {
            "success": pick.success,
            "message": pick.message,
            "score": pick.score,
            "view": pick.view_index,
        }
        if not pick.success:
            reason = pick.failure_reason or FailureReason.POLICY_REFUSED
            return {**record, "stage": "query_pick", "failure_reason": reason, "message": pick.message}
        laps("query_pick")
        request = QueryPlace.Request(
            scene_id=scene_id,
            view_grid_size=grid_k,
            pick_view_index=pick.view_index,
            pick_u=pick.u,
            pick_v=pick.v,
            pick_pose=pick.pick_pose,
        )
        place = call_service(policy.query_place, request, 1200.0)
        record["place"] = {"success": place.success, "message": place.message, "score": place.score}
        if not place.success:
            reason = place.failure_reason or FailureReason.POLICY_REFUSED
            return {**record, "stage": "query_place", "failure_reason": reason, "message": place.message}
        laps("query_place")
        T_pick, T_place = transform_from_msg(pick.pick_pose), transform_from_msg(place.place_pose)
        # The answers themselves, so that a miss can be replayed in its scene (rebuilt from the seed)
        # without the capture and fit: bench/replay_answers.py.
        record["T_base_tip_pick"], record["T_base_tip_place"] = pose_list(T_pick), pose_list(T_place)
        # For the log only: how far the policy's poses are from the oracle's (tip axis; yaw is free at pick).
        oracle = call_service(self.oracle, GetOraclePoses.Request(), 30.0)
        if oracle.success:
            record.update(oracle_errors(T_pick, T_place, oracle))
        self.arm.take_max_state_gap_s()
        result = self.runner.run_first(cup_turned_primitives(T_pick, T_place, SuctionPrimitiveConfig()))
        gap = max(self.arm.take_max_state_gap_s(), record.get("max_joint_states_gap_s", 0.0))
        record["max_joint_states_gap_s"] = round(gap, 3)
        laps("execute")
        # Which cup turn ran (records made before commit 2e01304 do not say; before 18b925e, none).
        if (turn_deg := cup_turn_deg(result.alternative)) is not None:
            record["cup_turn_deg"] = turn_deg
        evaluation = call_service(self.evaluate, EvaluateTask.Request(), 10.0)
        solved = bool(result.success and evaluation.task_succeeded)
        if not result.success:
            reason = result.reason or FailureReason.MOTION_BLOCKED
        else:
            reason = "" if solved else FailureReason.PLACE_MISSED
        record.update(
            success=solved,
            failure_reason=reason,
            stage="done" if result.success else "execute",
            message=result.message if not result.success else evaluation.message,
            position_error_mm=round(evaluation.position_error_m * 1e3, 2),
            rotation_error_deg=round(float(np.degrees(evaluation.rotation_error_rad)), 2),
        )
        laps.total()
        return record


def oracle_errors(T_pick: np.ndarray, T_place: np.ndarray, oracle: GetOraclePoses.Response) -> dict:
    """For the log only: how far the policy's poses are from the oracle's (tip axis; yaw is free at pick)."""
    T_opick, T_oplace = transform_from_msg(oracle.pick_pose), transform_from_msg(oracle.place_pose)
    return {
        "pick_error_mm": round(float(np.linalg.norm(T_pick[:3, 3] - T_opick[:3, 3])) * 1e3, 1),
        "pick_axis_error_deg": round(float(np.degrees(np.arccos(np.clip(T_pick[:3, 2] @ T_opick[:3, 2], -1, 1)))), 1),
        "place_error_mm": round(pose_error(T_place, T_oplace)[0] * 1e3, 1),
        "oracle_T_base_tip_pick": pose_list(T_opick),
        "oracle_T_base_tip_place": pose_list(T_oplace),
    }


def pose_list(T: np.ndarray) -> list[list[float]]:
    """A 4x4 pose as JSON (metres), to a micrometre and a microradian or so."""
    return np.round(np.asarray(T, dtype=float), 6).tolist()


def same_budget(record: dict, budget: FitBudget) -> bool:
    """Whether ``record`` was fitted with ``budget``. Records before ``fit_budget`` was written
    carry only the iterations a fit ran: those of a fixed-iteration budget must match it; an
    episode that ended before its fit says nothing and is taken as it is."""
    if "fit_budget" in record:
        return record["fit_budget"] == dataclasses.asdict(budget)
    if budget.iterations and "fit_iterations" in record:
        return record["fit_iterations"] == budget.iterations
    return True


def read_results(
    path: Path,
    digest: str,
    slot_mm: float | None,
    budget: FitBudget,
    runner: str = UNRECORDED_RUNNER,
    policy_parameters: dict | None = None,
) -> dict[int, dict]:
    """Episodes already recorded for these weights (same contents, wherever the file lies: a
    shipped copy resumes its candidate's run; a retrained checkpoint written over the old one
    starts a new evaluation) in a slot of this clearance, with this fit budget (an explicit
    ``--results`` must not mix 200- and 800-iteration fits), by this runner and with these
    policy-node parameters on top of the cell's."""
    if not path.is_file():
        return {}
    out = {}
    for line in path.read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            unrecorded = UNRECORDED_SLOT_CLEARANCE_MM if r.get("task") == "block-insertion" else None
            same_slot = r.get("slot_clearance_mm", unrecorded) == slot_mm
            same_runner = r.get("runner", UNRECORDED_RUNNER) == runner
            same_policy = r.get("policy_parameters", {}) == (policy_parameters or {})
            same = same_slot and same_budget(r, budget) and same_runner and same_policy
            if r.get("checkpoint_sha256") == digest and same:
                out[int(r["seed"])] = r
    return out


def append_result(path: Path, record: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        f.write(json.dumps(record) + "\n")
        f.flush()
        os.fsync(f.fileno())


class NodeProcesses:
    """The graph's node processes for an evaluation: started and waited for, and brought back when
    one dies during an episode (its output kept in ``log``, the episode counted a graph failure)."""

    def __init__(self, specs: list, log: Path) -> None:
        self.specs, self.log = specs, log
        self.group: ProcessGroup | None = None

    def start(self) -> bool:
        started = ProcessGroup(self.specs, echo=False).start()
        try:
            started.wait_ready(120.0)
        except RuntimeError as exc:
            print(exc, file=sys.stderr)
            started.stop()
            return False
        except BaseException:  # Ctrl-C while the nodes come up: none may be left running
            started.stop()
            raise
        self.group = started
        return True

    def mend(self, seed: int, records: list[dict]) -> bool:
        """After an episode: if a node died, mark ``records`` graph failures, keep its output and
        restart the graph. False when it cannot be restarted."""
        dead = self.group.failed() if self.group is not None else []
        if not dead:
            return True
        for record in records:
            record.update(
                success=False,
                stage="graph",
                failure_reason=FailureReason.NODE_LEFT,
                message=f"{', '.join(dead)} exited: {record.get('message')}",
            )
        with open(self.log, "a") as f:
            for name in dead:
                f.write(f"=== seed {seed}: {name} exited\n{self.group[name].output[-20000:]}\n")
        self.stop()
        return self.start()

    def stop(self) -> None:
        if self.group is not None:
            self.group.stop()
            self.group = None


def parse_parameters(values: list[str]) -> dict[str, object]:
    """``NAME=VALUE`` node parameters, the values read as YAML scalars (``2`` an int, ``true`` a bool)."""
    params: dict[str, object] = {}
    for value in values:
        name, sep, text = value.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"a parameter is NAME=VALUE, got {value!r}")
        params[name.strip()] = yaml.safe_load(text)
    return params


def failures_by_reason(records: list[dict]) -> dict[str, int]:
    """Failed episodes per ``failure_reason`` (records from before reasons were recorded: ``unrecorded``)."""
    counts: dict[str, int] = {}
    for r in records:
        if not r["success"]:
            reason = r.get("failure_reason") or "unrecorded"
            counts[reason] = counts.get(reason, 0) + 1
    return dict(sorted(counts.items()))


def stage_medians(records: list[dict]) -> dict[str, float | None]:
    """``median_<stage>_s`` over the records' kit-cycle stage times (``times_s``), each over the records that have it."""
    out = {}
    for stage in STAGES:
        values = [r["times_s"][stage] for r in records if stage in r.get("times_s", {})]
        out[f"median_{stage}_s"] = round(float(np.median(values)), 2) if values else None
    return out


def exit_on_sigterm() -> None:
    """A kill raises SystemExit, so the node processes started after this are stopped, too."""
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))


@contextlib.contextmanager
def evaluator_node(processes: NodeProcesses) -> Iterator[Evaluator]:
    """rclpy and a spun ``Evaluator``; on leaving, the node processes are stopped first (on SIGTERM
    they must go before anything can hang), then the node."""
    node, spinner = None, None
    try:
        # Python's SIGINT handling, not rclpy's: Ctrl-C raises KeyboardInterrupt, the finally below
        # stops the nodes and nothing is recorded; a job a script started in the background ignores
        # SIGINT (stop it with SIGTERM). rclpy's handler shut the context down even there, and the
        # loop then waited out its service and action timeouts (up to 600 s) to record the episode
        # as a graph failure.
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        node = Evaluator()
        spinner = BackgroundSpinner.for_node(node, num_threads=4)
        yield node
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second kill must not cut the cleanup short
        processes.stop()
        if spinner is not None:
            spinner.stop()
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


def running_slot_matches(node: Evaluator, slot_mm: float | None) -> bool:
    """Whether the running bridge scores block-insertion in a slot of ``slot_mm`` (None: not asked)."""
    if slot_mm is None:
        return True
    running_mm = slot_clearance_mm(node.bridge_parameters)
    if abs(running_mm - slot_mm) > 1e-6:
        print(f"evaluate: the running sim_bridge's slot is {running_mm:g} mm, not {slot_mm:g}", file=sys.stderr)
        return False
    return True
