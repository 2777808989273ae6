"""Kit-cycle benchmark: `kit_once` in the simulated cell at the cell's defaults, split into its stages.

    python bench/kit_cycle.py [--episodes 1] [--seed 201] [--distribution in-distribution]
        [--checkpoint PATH | --pose-source oracle] [--grid-k K] [--device cpu|cuda|auto]
        [--camera 1280x720] [--fit-after-capture]

Brings up the whole graph (sim bridge, capture, NeRF, policy, executor), each node its own
process, with the shipped `cell.yaml` (its fit budget included), and for each episode resets
block-insertion with a test (odd) seed (``--seed``, then every second seed) and runs
`ros2 run mira_executor kit_once --json`: capture, fit, render, policy and motion time next to the
paper's real-cell timings (about 1 min capture, 10 s NeRF, 2 s action optimisation on a GPU).
``--device`` runs the NeRF and policy nodes there (``cuda``: refused at start where there is none).
``--camera WxH`` gives the simulated wrist camera another size (the focal length scaled with the
width, the principal point at the centre; the default camera is 640x480, f = 450): the capture
set, the fit's rays and the transfer between nodes grow with it, the orthographic renders do not.
With the cell's default ``fit_while_capturing`` the fit runs on the views landed while the arm
moves on: ``fit_s`` is the fit after the capture (what it adds to the cycle) and
``fit_during_capture_s`` the part that ran during it (``--fit-after-capture``: the fit waits
for the whole capture, for comparison). The JSON line has ``success`` and
``total_s`` of the first episode, and over all of them ``episodes``, ``successes``,
``median_total_s``, ``median_<stage>_s`` and ``median_fit_during_capture_s``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

from bench_common import machine, private_dds_domain, spin_in_background

from mira_bringup.processes import NodeProcess, NodeSpec, ProcessGroup
from mira_bringup.stack import stack_with
from mira_common.service_call import call_service, create_client
from mira_interfaces.srv import ResetTask
from mira_policy.checkpoints import shipped_checkpoint

PAPER_S = {"capture_s": 60.0, "fit_s": 10.0, "render_s": None, "policy_s": 2.0, "motion_s": None}
STAGE_KEYS = ("capture_s", "fit_s", "render_s", "policy_s", "motion_s", "total_s")


def run_episode(node, reset, seed: int, distribution: str) -> dict | None:
    """Reset the scene and run one `kit_once --json`; its record (None: it printed none)."""
    request = ResetTask.Request(task="block-insertion", seed=seed, distribution=distribution)
    response = call_service(reset, request, 30.0, 15.0)
    if not response.success:
        raise RuntimeError(response.message)
    kit = NodeProcess(NodeSpec("mira_executor", "kit_once", arguments=["--json"]), echo=False)
    kit.process.wait()
    kit.stop()
    lines = [line for line in kit.lines if line.startswith("{")]
    print("\n".join(line for line in kit.lines if not line.startswith("{")), flush=True)
    if not lines:
        print(kit.output, file=sys.stderr)
        return None
    return {**json.loads(lines[-1]), "seed": seed}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1, help="cycles, each on a fresh scene")
    parser.add_argument("--seed", type=int, default=201, help="first block-insertion seed (odd: a test seed)")
    parser.add_argument("--distribution", default="in-distribution")
    parser.add_argument("--checkpoint", default="", help="policy checkpoint (default: the shipped 10-demo one)")
    parser.add_argument("--pose-source", choices=("policy", "oracle"), default="policy")
    parser.add_argument("--grid-k", type=int, default=0, help="k x k view grid (0: the policy node's default)")
    parser.add_argument("--device", default="", help="NeRF and policy nodes' device (default: cell.yaml's)")
    parser.add_argument("--camera", default="", help="WxH of the simulated wrist camera (default: cell.yaml's 640x480)")
    parser.add_argument("--fit-after-capture", action="store_true",
                        help="fit only once the capture has ended (not the default: fit_while_capturing false)")  # fmt: skip
    args = parser.parse_args()
    private_dds_domain()  # before any node or rclpy starts
    if args.episodes < 1 or args.seed % 2 == 0:
        parser.error("need --episodes >= 1 and an odd --seed (even seeds are demonstrations)")
    checkpoint = args.checkpoint or str(shipped_checkpoint("block-insertion", 10))
    overrides: dict[str, dict[str, object]] = {
        "policy_node": {"checkpoint": checkpoint},
        "executor_node": {"pose_source": args.pose_source, "view_grid_size": args.grid_k},
    }
    if args.fit_after_capture:
        overrides["executor_node"]["fit_while_capturing"] = False
    if args.device:
        overrides["policy_node"]["device"] = args.device
        overrides["nerf_node"] = {"device": args.device}
    if args.camera:
        try:
            width, height = (int(v) for v in args.camera.lower().split("x"))
        except ValueError:
            parser.error(f"--camera takes WxH, e.g. 1280x720, not {args.camera!r}")
        if not (64 <= width <= 4096 and 64 <= height <= 4096):
            parser.error(f"--camera {args.camera}: each side within 64..4096 pixels")
        f = 450.0 * width / 640.0
        overrides["sim_bridge"] = {
            "camera.width": width,
            "camera.height": height,
            "camera.fx": f,
            "camera.fy": f,
            "camera.cx": width / 2.0,
            "camera.cy": height / 2.0,
        }
    records: list[dict] = []
    with ProcessGroup(stack_with("sim-full", overrides, without=("console_node",)), echo=False) as group:
        try:
            group.wait_ready(120.0)
        except RuntimeError as exc:
            print(exc, file=sys.stderr)
            return 1
        node, spinner = spin_in_background("bench_kit_cycle")
        try:
            reset = create_client(node, ResetTask, "/mira_sim/reset_task")
            for i in range(args.episodes):
                record = run_episode(node, reset, args.seed + 2 * i, args.distribution)
                if record is None:
                    return 1
                records.append(record)
        except RuntimeError as exc:
            print(f"kit_cycle: the sim refused the scene: {exc}", file=sys.stderr)
            return 1
        finally:
            spinner.stop()
    print()
    print("| seed | success | " + " | ".join(k[:-2] for k in STAGE_KEYS) + " | failure reason |")
    print("|---|---|" + "---|" * len(STAGE_KEYS) + "---|")
    for r in records:
        cells = " | ".join(f"{r[k]:.1f}" for k in STAGE_KEYS)
        print(f"| {r['seed']} | {int(r['success'])} | {cells} | {r.get('failure_reason', '')} |")
    medians = {f"median_{k}": round(statistics.median(r[k] for r in records), 2) for k in STAGE_KEYS}
    print("| median | | " + " | ".join(f"{medians[f'median_{k}']:.1f}" for k in STAGE_KEYS) + " | |")
    print(
        "| paper, real cell | | "
        + " | ".join(f"~{PAPER_S[k]:.0f}" if PAPER_S.get(k) else "" for k in STAGE_KEYS)
        + " | |"
    )
    first = records[0]
    line = {
        "bench": "kit_cycle",
        "success": first["success"],
        "task_solved": first.get("task_solved"),
        **{k: round(first[k], 2) for k in STAGE_KEYS},
        "episodes": len(records),
        "successes": sum(bool(r["success"]) for r in records),
        **medians,
        "median_fit_during_capture_s": round(statistics.median(r.get("fit_during_capture_s", 0.0) for r in records), 2),
        "fit_iterations": [r.get("fit_iterations") for r in records],
        "failures_by_reason": failure_counts(records),
        "max_joint_states_gap_s": max(r.get("max_joint_states_gap_s", 0.0) for r in records),
        "seeds": [r["seed"] for r in records],
        "distribution": args.distribution,
        "fit_while_capturing": not args.fit_after_capture,
        "pose_source": args.pose_source,
        "checkpoint": checkpoint if args.pose_source == "policy" else None,
        "grid_k": args.grid_k,
        "device": args.device or "cell.yaml",
        "camera": args.camera or "640x480",
        "machine": machine(),
    }
    print(json.dumps(line))
    return 0


def failure_counts(records: list[dict]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for r in records:
        if not r["success"]:
            reason = r.get("failure_reason") or "unrecorded"
            counts[reason] = counts.get(reason, 0) + 1
    return counts


if __name__ == "__main__":
    sys.exit(main())
