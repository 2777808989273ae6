"""Kit-cycle benchmark: one `kit_once` in the simulated cell, split into its stages.

    python bench/kit_cycle.py [--seed 1] [--checkpoint PATH | --pose-source oracle] [--fit-seconds S] [--grid-k K]

Brings up the whole graph (sim bridge, capture, NeRF, policy, executor), each node its own
process, resets block-insertion with a test (odd) seed, runs `ros2 run mira_executor kit_once`
and reports capture, fit, render, policy and motion time next to the paper's real-cell
timings (about 1 min capture, 10 s NeRF, 2 s action optimisation on a GPU).
"""

from __future__ import annotations

import argparse
import json
import sys

from bench_common import machine, private_dds_domain, spin_in_background

private_dds_domain()

from mira_bringup.processes import NodeProcess, NodeSpec, ProcessGroup  # noqa: E402
from mira_bringup.stack import stack_with  # noqa: E402
from mira_common.service_call import call_service, create_client  # noqa: E402
from mira_interfaces.srv import ResetTask  # noqa: E402
from mira_policy.checkpoints import shipped_checkpoint  # noqa: E402

PAPER_S = {"capture_s": 60.0, "fit_s": 10.0, "render_s": None, "policy_s": 2.0, "motion_s": None}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1, help="block-insertion scene seed (odd: a test seed)")
    parser.add_argument("--distribution", default="in-distribution")
    parser.add_argument("--checkpoint", default="", help="policy checkpoint (default: the shipped 10-demo one)")
    parser.add_argument("--pose-source", choices=("policy", "oracle"), default="policy")
    parser.add_argument(
        "--fit-seconds", type=float, default=20.0, help="NeRF fit budget (the checkpoint saw 20 s fits)"
    )
    parser.add_argument("--grid-k", type=int, default=11, help="k x k view grid")
    args = parser.parse_args()
    checkpoint = args.checkpoint or str(shipped_checkpoint("block-insertion", 10))
    executor = {"pose_source": args.pose_source, "fit_time_budget_s": args.fit_seconds, "view_grid_size": args.grid_k}
    specs = stack_with("sim-full", {"policy_node": {"checkpoint": checkpoint}, "executor_node": executor})
    with ProcessGroup(specs, echo=False) as group:
        try:
            group.wait_ready(120.0)
        except RuntimeError as exc:
            print(exc, file=sys.stderr)
            return 1
        node, spinner = spin_in_background("bench_kit_cycle")
        reset = create_client(node, ResetTask, "/mira_sim/reset_task")
        request = ResetTask.Request(task="block-insertion", seed=args.seed, distribution=args.distribution)
        response = call_service(reset, request, 30.0, 15.0)
        if not response.success:
            print(response.message, file=sys.stderr)
            return 1
        kit = NodeProcess(NodeSpec("mira_executor", "kit_once", arguments=["--json"]), echo=False)
        kit.process.wait()
        kit.stop()
        spinner.stop()
    lines = [line for line in kit.lines if line.startswith("{")]
    if not lines:
        print(kit.output, file=sys.stderr)
        return 1
    record = json.loads(lines[-1])
    print("\n".join(line for line in kit.lines if not line.startswith("{")))
    print()
    print("| stage | this machine (s) | paper, real cell (s) |")
    print("|---|---|---|")
    for key in ("capture_s", "fit_s", "render_s", "policy_s", "motion_s", "total_s"):
        paper = PAPER_S.get(key)
        print(f"| {key[:-2]} | {record[key]:.1f} | {'' if paper is None else f'~{paper:.0f}'} |")
    figures = {k: round(record[k], 2) for k in ("capture_s", "fit_s", "render_s", "policy_s", "motion_s", "total_s")}
    line = {
        "bench": "kit_cycle",
        "success": record["success"],
        "task_solved": record.get("task_solved"),
        **figures,
        "seed": args.seed,
        "pose_source": args.pose_source,
        "checkpoint": checkpoint if args.pose_source == "policy" else None,
        "grid_k": args.grid_k,
        "fit_seconds": args.fit_seconds,
        "machine": machine(),
    }
    print(json.dumps(line))
    return 0


if __name__ == "__main__":
    sys.exit(main())
