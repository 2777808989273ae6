"""``ros2 run mira_executor kit_once``: run one kitting cycle against the running graph.

Sends a ``/mira/kit`` goal, prints each stage as it goes and a summary at the end. In the
simulated cell it also asks ``/mira_sim/evaluate`` whether the part really went in. Exits 0
only when the cycle succeeded (and, in simulation, the task is solved).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import rclpy
from rclpy.utilities import remove_ros_args

from mira_common.action_call import run_action
from mira_common.cycle_failure import FailureReason
from mira_common.node_runner import node_in_background
from mira_common.ros_conversions import transform_from_msg
from mira_common.service_call import ServiceError, call_service, create_client
from mira_interfaces.action import Kit
from mira_interfaces.srv import EvaluateTask


def main(argv: list[str] | None = None) -> int:
    args_in = remove_ros_args(sys.argv if argv is None else argv)[1:]
    parser = argparse.ArgumentParser(prog="kit_once", description=__doc__.splitlines()[0])
    parser.add_argument("--view-grid", type=int, default=0, help="k for a k x k view grid (0: the policy's default)")
    parser.add_argument("--task", default="", help="whose model chooses the poses (default: the policy node's task)")
    parser.add_argument("--dry-run", action="store_true", help="plan the poses but do not move the parts")
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds to wait for the cycle")
    parser.add_argument("--json", action="store_true", help="also print the result as one JSON line")
    args = parser.parse_args(args_in)
    try:
        with node_in_background(lambda: rclpy.create_node("kit_once"), argv) as node:
            return run_cycle(node, args)
    except KeyboardInterrupt:  # run_action has asked for a cycle in flight to be cancelled
        print(
            "kit_once: interrupted; a cycle in flight was asked to cancel (the executor stops the robot)",
            file=sys.stderr,
        )
        return 130


def run_cycle(node, args: argparse.Namespace) -> int:
    """Send the goal, show its stages, print the summary; the exit code."""
    last_stage = [""]

    def show(fb, handle) -> None:
        if fb.stage != last_stage[0]:
            print(f"[kit] {fb.stage}", flush=True)
            last_stage[0] = fb.stage

    try:
        outcome = run_action(
            node,
            Kit,
            "/mira/kit",
            Kit.Goal(view_grid_size=args.view_grid, dry_run=args.dry_run, task=args.task),
            args.timeout,
            show,
        )
    except TimeoutError as exc:  # no result: the cycle timed out, or the executor went away
        print(f"\nkit cycle: FAILURE - {exc}", flush=True)
        return 1
    if not outcome.accepted:
        print("kit_once: /mira/kit refused the goal (another cycle running?)", file=sys.stderr)
        return 1
    r = outcome.result
    evaluation = None
    evaluate = create_client(node, EvaluateTask, "/mira_sim/evaluate")
    if r.success and not args.dry_run and evaluate.wait_for_service(timeout_sec=1.0):
        try:
            evaluation = call_service(evaluate, EvaluateTask.Request(), 10.0)
        except ServiceError:
            evaluation = None
    solved = evaluation.task_succeeded if evaluation is not None and evaluation.success else None
    ok = r.success and solved is not False
    reason = r.failure_reason if not r.success else ("" if ok else FailureReason.PLACE_MISSED)
    print()
    print(f"kit cycle: {'SUCCESS' if ok else 'FAILURE'} - {r.message}" + (f" [{reason}]" if reason else ""))
    if r.scene_id:
        print(f"  scene: {r.scene_id}")
    if r.success:
        print(f"  pick  at {np.round(transform_from_msg(r.pick_pose)[:3, 3], 3).tolist()} m")
        print(f"  place at {np.round(transform_from_msg(r.place_pose)[:3, 3], 3).tolist()} m")
    if evaluation is not None and evaluation.success:
        verdict = "solved" if evaluation.task_succeeded else "NOT solved"
        print(f"  simulator: task {verdict} ({evaluation.message})")
    print(
        f"  stages: capture {r.capture_s:.1f} s, fit {r.fit_s:.1f} s after it ({r.fit_iterations} iterations, "
        f"{r.fit_during_capture_s:.1f} s of them while capturing), "
        f"render {r.render_s:.1f} s, policy {r.policy_s - r.render_s:.1f} s, "
        f"motion {r.motion_s:.1f} s, total {r.total_s:.1f} s"
    )
    if args.json:
        record = {
            "success": bool(ok),
            "cycle_success": bool(r.success),
            "task_solved": solved,
            "message": r.message,
            "failure_reason": str(reason),
            "fit_iterations": r.fit_iterations,
            "fit_psnr_db": r.fit_psnr_db,
            "max_joint_states_gap_s": r.max_joint_states_gap_s,
            "capture_s": r.capture_s,
            "fit_s": r.fit_s,
            "fit_during_capture_s": r.fit_during_capture_s,
            "render_s": r.render_s,
            "policy_s": r.policy_s - r.render_s,
            "motion_s": r.motion_s,
            "total_s": r.total_s,
        }
        if evaluation is not None and evaluation.success:
            record["position_error_m"] = evaluation.position_error_m
            record["rotation_error_rad"] = evaluation.rotation_error_rad
        print(json.dumps(record), flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
