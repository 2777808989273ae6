"""Success rate of the learned policy through the whole graph: capture, NeRF, policy, suction primitive.

    python bench/evaluate.py --task block-insertion --distribution in-distribution --demos 10 \
        --episodes 50 [--seed-offset 0] [--checkpoint PATH] [--fit-seconds S | --fit-iterations N] [--grid-k K] \
        [--slot-clearance-mm MM]

Test scenes use odd seeds only (``mira_policy.seeds``; demonstrations use even ones): episode i has
seed ``evaluation_seed(seed_offset + i)``. ``--split validation`` runs the validation layouts
instead (odd seeds from 1001, those ``bench/policy_fit.py --data`` replays), to compare the graph
with the replay on the same scenes; its summary never goes beside the checkpoint. Per episode:
reset the task, capture, fit, query pick, query place, execute the primitive
(``mira_executor.primitive_runner``), score with ``/mira_sim/evaluate``. Each episode's result is
appended as one JSON line to ``--results`` when it finishes, and seeds already there (for the same
weights) are not run again, so an interrupted evaluation resumes. Starts the bridge, capture,
NeRF and policy nodes itself unless ``--use-running-graph``. Ends with a table and one JSON line
(task, distribution, demos, split, episodes, successes, success_rate, slot_clearance_mm, machine).
block-insertion's slot is the bridge's parameter ``block_insertion.slot_clearance_m``; a slot other
than the task's default (``--slot-clearance-mm``) is scored apart (``-slot<MM>mm`` in the names).
"""

from __future__ import annotations

import argparse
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

from bench_common import default_slot_clearance_mm, machine, private_dds_domain

private_dds_domain()

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.client import Client  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402

from mira_bringup.processes import ProcessGroup  # noqa: E402
from mira_bringup.stack import stack_with  # noqa: E402
from mira_common.action_call import run_action  # noqa: E402
from mira_common.arm_client import ArmClient  # noqa: E402
from mira_common.cell_geometry import DEFAULT_T_FLANGE_TIP  # noqa: E402
from mira_common.fit_budget import FitBudget, add_fit_budget_arguments, fit_budget_from_arguments  # noqa: E402
from mira_common.frames import pose_error  # noqa: E402
from mira_common.node_runner import BackgroundSpinner  # noqa: E402
from mira_common.ros_conversions import transform_from_msg  # noqa: E402
from mira_common.service_call import ServiceError, call_service, create_client  # noqa: E402
from mira_common.sim_scene import sim_bridge_parameters_client, slot_clearance_mm  # noqa: E402
from mira_common.suction_primitive import SuctionPrimitiveConfig, cup_turn_deg, cup_turned_primitives  # noqa: E402
from mira_executor.primitive_runner import SuctionClient, SuctionPrimitiveRunner  # noqa: E402
from mira_interfaces.action import Capture, FitScene  # noqa: E402
from mira_interfaces.srv import EvaluateTask, GetOraclePoses, QueryPick, QueryPlace, ResetTask  # noqa: E402
from mira_policy.checkpoints import (  # noqa: E402
    checkpoint_digest,
    data_root,
    default_checkpoint,
    evaluation_summary_path,
    shipped_checkpoint,
    write_json_atomic,
)
from mira_policy.seeds import split_seed  # noqa: E402

# Every record before the slot's clearance was recorded was made with the 3 mm slot.
UNRECORDED_SLOT_CLEARANCE_MM = 3.0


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
        record: dict = {"task": task, "distribution": distribution, "seed": seed, "success": False}
        laps = Laps(record.setdefault("times_s", {}))
        scene_id = self.fit_scene(record, laps, budget)
        if scene_id is None:
            return record
        return self.act(record, laps, scene_id, grid_k, self.policy)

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
            record.update(stage="capture", message=getattr(capture, "message", "rejected"))
            return None
        laps("capture")
        goal = FitScene.Goal(capture_set=capture.capture_set, **budget.goal_fields())
        fit = run_action(self, FitScene, "/mira/fit_scene", goal, budget.wait_s(600.0)).result
        if fit is None or not fit.success:
            record.update(stage="fit", message=getattr(fit, "message", "rejected"))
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
            return {**record, "stage": "query_pick", "message": pick.message}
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
            return {**record, "stage": "query_place", "message": place.message}
        laps("query_place")
        T_pick, T_place = transform_from_msg(pick.pick_pose), transform_from_msg(place.place_pose)
        # The answers themselves, so that a miss can be replayed in its scene (rebuilt from the seed)
        # without the capture and fit: bench/replay_answers.py.
        record["T_base_tip_pick"], record["T_base_tip_place"] = pose_list(T_pick), pose_list(T_place)
        # For the log only: how far the policy's poses are from the oracle's (tip axis; yaw is free at pick).
        oracle = call_service(self.oracle, GetOraclePoses.Request(), 30.0)
        if oracle.success:
            T_opick, T_oplace = transform_from_msg(oracle.pick_pose), transform_from_msg(oracle.place_pose)
            record["pick_error_mm"] = round(float(np.linalg.norm(T_pick[:3, 3] - T_opick[:3, 3])) * 1e3, 1)
            record["pick_axis_error_deg"] = round(
                float(np.degrees(np.arccos(np.clip(T_pick[:3, 2] @ T_opick[:3, 2], -1, 1)))), 1
            )
            record["place_error_mm"] = round(pose_error(T_place, T_oplace)[0] * 1e3, 1)
            record["oracle_T_base_tip_pick"], record["oracle_T_base_tip_place"] = (
                pose_list(T_opick),
                pose_list(T_oplace),
            )
        result = self.runner.run_first(cup_turned_primitives(T_pick, T_place, SuctionPrimitiveConfig()))
        laps("execute")
        # Which cup turn ran (records made before commit 2e01304 do not say; before 18b925e, none).
        if (turn_deg := cup_turn_deg(result.alternative)) is not None:
            record["cup_turn_deg"] = turn_deg
        evaluation = call_service(self.evaluate, EvaluateTask.Request(), 10.0)
        record.update(
            success=bool(result.success and evaluation.task_succeeded),
            stage="done" if result.success else "execute",
            message=result.message if not result.success else evaluation.message,
            position_error_mm=round(evaluation.position_error_m * 1e3, 2),
            rotation_error_deg=round(float(np.degrees(evaluation.rotation_error_rad)), 2),
        )
        laps.total()
        return record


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


def read_results(path: Path, digest: str, slot_mm: float | None, budget: FitBudget) -> dict[int, dict]:
    """Episodes already recorded for these weights (same contents, wherever the file lies: a
    shipped copy resumes its candidate's run; a retrained checkpoint written over the old one
    starts a new evaluation) in a slot of this clearance and with this fit budget (an explicit
    ``--results`` must not mix 200- and 800-iteration fits)."""
    if not path.is_file():
        return {}
    out = {}
    for line in path.read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            unrecorded = UNRECORDED_SLOT_CLEARANCE_MM if r.get("task") == "block-insertion" else None
            same_slot = r.get("slot_clearance_mm", unrecorded) == slot_mm
            if r.get("checkpoint_sha256") == digest and same_slot and same_budget(r, budget):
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
            record.update(success=False, stage="graph", message=f"{', '.join(dead)} exited: {record.get('message')}")
        with open(self.log, "a") as f:
            for name in dead:
                f.write(f"=== seed {seed}: {name} exited\n{self.group[name].output[-20000:]}\n")
        self.stop()
        return self.start()

    def stop(self) -> None:
        if self.group is not None:
            self.group.stop()
            self.group = None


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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="block-insertion")
    parser.add_argument("--distribution", default="in-distribution", help="in-distribution | out-of-distribution")
    parser.add_argument("--demos", type=int, default=10, help="demonstrations behind the checkpoint (selects it)")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument(
        "--seed-offset", type=int, default=0, help="first seed index in --split (test: seed = 2 (offset + i) + 1)"
    )
    parser.add_argument(
        "--split", choices=("test", "validation"), default="test", help="validation: the layouts policy_fit replays"
    )
    parser.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="default: the shipped checkpoints/<task>-<demos>demos/last.pt, else data/checkpoints/...",
    )
    parser.add_argument("--results", type=Path, default=None, help="JSON lines file (default under data/results/)")
    add_fit_budget_arguments(parser, "scores then do not depend on the machine's speed")
    parser.add_argument("--grid-k", type=int, default=0, help="view grid k x k (0: the policy node's default, 11)")
    parser.add_argument(
        "--slot-clearance-mm",
        type=float,
        default=default_slot_clearance_mm(),
        help="block-insertion's slot, per side (default: the task's, as Ravens' fixture; 3: the tighter slot "
        "of the scores before 2026-12-19)",
    )
    parser.add_argument("--use-running-graph", action="store_true", help="do not start the nodes")
    args = parser.parse_args()
    budget = fit_budget_from_arguments(parser, args)
    exit_on_sigterm()
    shipped = shipped_checkpoint(args.task, args.demos)
    fallback = shipped if shipped.is_file() else default_checkpoint(args.task, args.demos)
    checkpoint = (args.checkpoint or fallback).resolve()
    if not checkpoint.is_file():
        print(f"evaluate: no checkpoint at {checkpoint} (train one with `ros2 run mira_policy train`)", file=sys.stderr)
        return 1
    digest = checkpoint_digest(checkpoint.read_bytes())
    # One results file per checkpoint directory (ablations do not mix with the shipped model) and
    # per iteration budget (resuming must not mix fixed-iteration fits with time-budgeted ones).
    budget_tag = f"-fit{budget.iterations}it" if budget.iterations else ""
    split_tag = "" if args.split == "test" else f"-{args.split}"
    slot_mm = args.slot_clearance_mm if args.task == "block-insertion" else None
    # a slot other than the task's default is a scene variant, scored apart
    variant = "" if slot_mm in (None, default_slot_clearance_mm()) else f"-slot{slot_mm:g}mm"
    results_path = args.results or (
        data_root()
        / "results"
        / f"evaluate-{args.distribution}-{checkpoint.parent.name}{budget_tag}{split_tag}{variant}.jsonl"
    )
    seeds = [split_seed(args.split, args.seed_offset + i) for i in range(args.episodes)]
    done = read_results(results_path, digest, slot_mm, budget)

    # the executor node is not needed: this script runs the suction primitive itself
    overrides: dict[str, dict[str, object]] = {"policy_node": {"checkpoint": str(checkpoint)}}
    if slot_mm is not None:
        overrides["sim_bridge"] = {"block_insertion.slot_clearance_m": slot_mm * 1e-3}
    specs = stack_with("sim-full", overrides, without=("executor_node",))

    processes = NodeProcesses(specs, results_path.with_suffix(".nodes.log"))
    todo = [s for s in seeds if s not in done]
    if not args.use_running_graph and todo and not processes.start():
        return 1
    with evaluator_node(processes) as node:
        if todo and not running_slot_matches(node, slot_mm):
            return 1
        for seed in todo:
            t0 = time.monotonic()
            try:
                record = node.episode(args.task, args.distribution, seed, budget, args.grid_k)
            except (ServiceError, TimeoutError) as exc:
                record = {"task": args.task, "distribution": args.distribution, "seed": seed, "success": False,
                          "stage": "graph", "message": str(exc)}  # fmt: skip
            record.update(
                checkpoint=str(checkpoint),
                checkpoint_sha256=digest,
                demos=args.demos,
                slot_clearance_mm=slot_mm,
                fit_budget=dataclasses.asdict(budget),
                wall_s=round(time.monotonic() - t0, 1),
            )
            restarted = processes.mend(seed, [record])
            append_result(results_path, record)
            if not restarted:
                return 1
            done[seed] = record
            n_done = sum(s in done for s in seeds)
            wins = sum(done[s]["success"] for s in seeds if s in done)
            verdict = "SUCCESS" if record["success"] else f"FAILURE at {record.get('stage')}"
            print(f"[{n_done}/{len(seeds)}] seed {seed}: {verdict} - {record.get('message', '')} "
                  f"({record['wall_s']:.0f} s; {wins}/{n_done} so far)", flush=True)  # fmt: skip
    rows = [done[s] for s in seeds if s in done]
    successes = sum(r["success"] for r in rows)
    print("\n| seed | success | stage | pick err mm | place err mm | wall s |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['seed']} | {int(r['success'])} | {r.get('stage', '')} | {r.get('pick_error_mm', '')} | "
              f"{r.get('place_error_mm', '')} | {r.get('wall_s', '')} |")  # fmt: skip
    print(f"\n{args.task} {args.distribution}, {args.demos} demos: {successes}/{len(rows)} succeeded")
    walls = [r["wall_s"] for r in rows if "wall_s" in r]
    summary = {
        "bench": "evaluate",
        "task": args.task,
        "distribution": args.distribution,
        "demos": args.demos,
        "split": args.split,
        "episodes": len(rows),
        "successes": successes,
        "success_rate": round(successes / len(rows), 4) if rows else None,
        "seeds": [r["seed"] for r in rows],
        "checkpoint": str(checkpoint),
        "checkpoint_sha256": digest,
        "fit_seconds": args.fit_seconds,
        "fit_iterations": args.fit_iterations,
        "grid_k": args.grid_k,
        "slot_clearance_mm": slot_mm,
        # episodes resumed from bench/ablation_graph.py's records carry no wall_s: not timed here
        "mean_wall_s": round(float(np.mean(walls)), 1) if walls else None,
        "machine": machine(),
    }
    # The score is recorded next to the checkpoint it belongs to (with run.json: command and seed).
    scored = results_path.with_suffix(".summary.json")  # the scores next to a checkpoint are test scores
    if args.split == "test":
        scored = evaluation_summary_path(checkpoint, args.task, args.distribution, digest, len(rows), scored, variant)
        if scored.parent != checkpoint.parent:
            print(
                f"evaluate: {checkpoint.parent} records more episodes of these weights; "
                "this summary goes beside the results"
            )
    write_json_atomic(scored, {**summary, "command": "python bench/evaluate.py " + " ".join(sys.argv[1:])})
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # the nodes are stopped by then; the finished episodes are on disk
        print("evaluate: interrupted; rerun the same command to resume", file=sys.stderr)
        sys.exit(130)
