"""Success rate of the learned policy through the whole graph: capture, NeRF, policy, suction primitive.

    python bench/evaluate.py --task block-insertion --distribution in-distribution --demos 10 \
        --episodes 50 [--seed-offset 0] [--checkpoint PATH] [--fit-seconds S | --fit-iterations N] [--grid-k K] \
        [--slot-clearance-mm MM] [--runner kit|bench]

Each episode is one ``/mira/kit`` cycle of the executor node in the graph (``--runner kit``, the
default): exactly what ``kit_once`` and the console run, at the cell's defaults unless a fit
budget or grid is given. ``--runner bench`` runs the stages from this script instead (capture,
fit, pick and place queries, the suction primitive in-process), as ``bench/ablation_graph.py``
does to act with several policies on one fit; its scores are apart from the kit's.

Test scenes use odd seeds only (``mira_policy.seeds``; demonstrations use even ones): episode i has
seed ``evaluation_seed(seed_offset + i)``. ``--split validation`` runs the validation layouts
instead (odd seeds from 1001, those ``bench/policy_fit.py --data`` replays), to compare the graph
with the replay on the same scenes; its summary never goes beside the checkpoint. Per episode:
reset the task, ask the oracle where it would pick and place (for the log only), run the cycle,
score with ``/mira_sim/evaluate``; every record has a ``failure_reason`` from
``mira_common.cycle_failure`` (``place_missed`` when the cycle ended but the task is not solved)
and the cycle's stage times. Each episode's result is
appended as one JSON line to ``--results`` when it finishes, and seeds already there (for the same
weights) are not run again, so an interrupted evaluation resumes. Starts the bridge, capture,
NeRF, policy and executor nodes itself unless ``--use-running-graph``. Ends with a table and one
JSON line (task, distribution, demos, split, episodes, successes, success_rate, slot_clearance_mm,
failures_by_reason, median_total_s and median_<stage>_s, machine).
block-insertion's slot is the bridge's parameter ``block_insertion.slot_clearance_m``; a slot other
than the task's default (``--slot-clearance-mm``) is scored apart (``-slot<MM>mm`` in the names).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
from bench_common import default_slot_clearance_mm, machine, private_dds_domain
from graph_evaluation import (
    RUNNERS,
    NodeProcesses,
    append_result,
    evaluator_node,
    exit_on_sigterm,
    failures_by_reason,
    parse_parameters,
    read_results,
    running_slot_matches,
    stage_medians,
)

from mira_bringup.stack import stack_with
from mira_common.action_call import ActionServerGone, ActionServerUnavailable
from mira_common.cycle_failure import FailureReason, is_plumbing
from mira_common.fit_budget import add_fit_budget_arguments, fit_budget_from_arguments
from mira_common.service_call import ServiceError, ServiceUnavailable
from mira_policy.checkpoints import (
    checkpoint_digest,
    data_root,
    default_checkpoint,
    evaluation_summary_path,
    shipped_checkpoint,
    write_json_atomic,
)
from mira_policy.seeds import split_seed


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
        "of the oldest records)",
    )
    parser.add_argument("--use-running-graph", action="store_true", help="do not start the nodes")
    parser.add_argument(
        "--policy-param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a policy-node parameter on top of cell.yaml (a search setting to score; recorded, scored apart)",
    )
    parser.add_argument(
        "--runner",
        choices=RUNNERS,
        default="kit",
        help="kit: each episode is a /mira/kit cycle of the executor node (what users run); bench: this "
        "script runs the stages itself (scored apart)",
    )
    args = parser.parse_args()
    budget = fit_budget_from_arguments(parser, args)
    try:
        policy_parameters = parse_parameters(args.policy_param)
    except ValueError as exc:
        parser.error(str(exc))
    exit_on_sigterm()
    private_dds_domain()  # before any node or rclpy starts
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
    runner_tag = "" if args.runner == "kit" else f"-{args.runner}"
    params_tag = "".join(f"-{k}{v}" for k, v in sorted(policy_parameters.items()))
    slot_mm = args.slot_clearance_mm if args.task == "block-insertion" else None
    # a slot other than the task's default is a scene variant, scored apart
    variant = "" if slot_mm in (None, default_slot_clearance_mm()) else f"-slot{slot_mm:g}mm"
    results_path = args.results or (
        data_root()
        / "results"
        / f"evaluate-{args.distribution}-{checkpoint.parent.name}{budget_tag}{split_tag}{variant}{runner_tag}{params_tag}.jsonl"
    )
    seeds = [split_seed(args.split, args.seed_offset + i) for i in range(args.episodes)]
    done = read_results(results_path, digest, slot_mm, budget, args.runner, policy_parameters)

    # the checkpoint is the policy node's model of the evaluated task (its default task)
    served = {"checkpoint": str(checkpoint), "task": args.task}
    overrides: dict[str, dict[str, object]] = {"policy_node": {**policy_parameters, **served}}
    if slot_mm is not None:
        overrides["sim_bridge"] = {"block_insertion.slot_clearance_m": slot_mm * 1e-3}
    # the bench runner runs the suction primitive itself: no executor node beside it
    specs = stack_with(
        "sim-full",
        overrides,
        without=("executor_node", "console_node") if args.runner == "bench" else ("console_node",),
    )

    processes = NodeProcesses(specs, results_path.with_suffix(".nodes.log"))
    todo = [s for s in seeds if s not in done]
    if not args.use_running_graph and todo and not processes.start():
        return 1
    with evaluator_node(processes) as node:
        if todo and not running_slot_matches(node, slot_mm):
            return 1
        for seed in todo:
            t0 = time.monotonic()
            episode = node.kit_episode if args.runner == "kit" else node.episode
            try:
                record = episode(args.task, args.distribution, seed, budget, args.grid_k)
            except (ServiceError, TimeoutError) as exc:
                gone = isinstance(exc, (ServiceUnavailable, ActionServerGone, ActionServerUnavailable))
                record = {"task": args.task, "distribution": args.distribution, "seed": seed, "success": False,
                          "runner": args.runner, "stage": "graph", "message": str(exc),
                          "failure_reason": FailureReason.NODE_LEFT if gone else FailureReason.NO_ANSWER}  # fmt: skip
            if record.get("stage") == "reset":  # not an outcome of the cycle: the arguments or the sim are wrong
                print(f"evaluate: the sim refused to set up seed {seed}: {record.get('message')}", file=sys.stderr)
                return 1
            record.update(
                checkpoint=str(checkpoint),
                checkpoint_sha256=digest,
                policy_parameters=policy_parameters,
                split=args.split,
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
            verdict = (
                "SUCCESS" if record["success"] else f"FAILURE ({record.get('failure_reason') or record.get('stage')})"
            )
            print(f"[{n_done}/{len(seeds)}] seed {seed}: {verdict} - {record.get('message', '')} "
                  f"({record['wall_s']:.0f} s; {wins}/{n_done} so far)", flush=True)  # fmt: skip
    rows = [done[s] for s in seeds if s in done]
    successes = sum(r["success"] for r in rows)
    print("\n| seed | success | failure reason | pick err mm | place err mm | cycle s | wall s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['seed']} | {int(r['success'])} | {r.get('failure_reason', r.get('stage', ''))} | "
              f"{r.get('pick_error_mm', '')} | {r.get('place_error_mm', '')} | "
              f"{r.get('times_s', {}).get('total', '')} | {r.get('wall_s', '')} |")  # fmt: skip
    print(f"\n{args.task} {args.distribution}, {args.demos} demos: {successes}/{len(rows)} succeeded")
    walls = [r["wall_s"] for r in rows if "wall_s" in r]
    failures = failures_by_reason(rows)
    if failures:
        print("failures: " + ", ".join(f"{reason} {count}" for reason, count in failures.items()))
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
        "runner": args.runner,
        "policy_parameters": policy_parameters,
        "failures_by_reason": failures,
        "plumbing_failures": sum(count for reason, count in failures.items() if is_plumbing(reason)),
        **stage_medians(rows),
        "max_joint_states_gap_s": max((r.get("max_joint_states_gap_s", 0.0) for r in rows), default=None),
        # episodes resumed from bench/ablation_graph.py's records carry no wall_s: not timed here
        "mean_wall_s": round(float(np.mean(walls)), 1) if walls else None,
        "machine": machine(),
    }
    # The score is recorded next to the checkpoint it belongs to (with run.json: command and seed).
    scored = results_path.with_suffix(".summary.json")  # the scores next to a checkpoint are test scores
    if args.split == "test":
        # Runners, fit budgets and search settings are scored apart: each has its own summary there.
        kind = variant + budget_tag + ("-kit" if args.runner == "kit" else "") + params_tag
        scored = evaluation_summary_path(checkpoint, args.task, args.distribution, digest, len(rows), scored, kind)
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
