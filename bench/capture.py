"""Capture benchmark: one default 30-view capture in the sim cell, timed and checked against the truth.

    python bench/capture.py [--seed N] [--repeats K]

Starts the sim bridge and the capture node as separate processes, calls /mira/capture,
and splits the wall time into planning, motion (moves + settling) and image wait. Each
recorded camera pose is compared with the simulator's true camera pose at that image.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from bench_common import machine, private_dds_domain, spin_in_background
from geometry_msgs.msg import PoseStamped
from rclpy.qos import QoSProfile

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeSpec, ProcessGroup
from mira_common.action_call import run_action
from mira_common.frames import pose_error
from mira_common.ros_conversions import capture_set_from_msg, time_from_msg, transform_from_msg
from mira_common.service_call import call_service, create_client
from mira_interfaces.action import Capture
from mira_interfaces.srv import ResetTask


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1, help="block-insertion scene seed")
    parser.add_argument("--repeats", type=int, default=1, help="captures to run (figures are the mean)")
    args = parser.parse_args()
    private_dds_domain()  # before any node or rclpy starts
    params = [config_file("cell.yaml")]
    specs = [
        NodeSpec("mira_sim_bridge", "sim_bridge", "sim_bridge", parameter_files=params),
        NodeSpec("mira_perception", "capture_node", "capture_node", parameter_files=params),
    ]
    rows = []
    with ProcessGroup(specs, echo=False) as group:
        try:
            group.wait_ready()
        except RuntimeError as exc:
            print(exc, file=sys.stderr)
            return 1
        node, spinner = spin_in_background("bench_capture")
        reset = create_client(node, ResetTask, "/mira_sim/reset_task")
        truth: list[PoseStamped] = []
        node.create_subscription(PoseStamped, "/mira_sim/true_camera_pose", truth.append, QoSProfile(depth=1000))
        for k in range(args.repeats):
            request = ResetTask.Request(task="block-insertion", seed=args.seed, distribution="in-distribution")
            assert call_service(reset, request, 30.0, 15.0).success
            time.sleep(0.5)
            t0 = time.monotonic()
            outcome = run_action(node, Capture, "/mira/capture", Capture.Goal(), 300.0)
            total = time.monotonic() - t0
            result = outcome.result
            if not result.success:
                print(f"capture failed: {result.message}", file=sys.stderr)
                return 1
            capture = capture_set_from_msg(result.capture_set)
            stamps = np.array([time_from_msg(m.header.stamp) for m in truth])
            errors = []
            for T, stamp in zip(capture.T_base_camera, capture.stamps_s):
                i = int(np.argmin(np.abs(stamps - stamp)))
                errors.append(pose_error(T, transform_from_msg(truth[i].pose)))
            rows.append(
                {
                    "views": len(capture),
                    "total_s": total,
                    "planning_s": result.planning_s,
                    "motion_s": result.motion_s,
                    "image_wait_s": result.image_wait_s,
                    "pose_error_mm_max": max(e[0] for e in errors) * 1e3,
                    "pose_error_deg_max": float(np.degrees(max(e[1] for e in errors))),
                }
            )
            print(f"capture {k + 1}/{args.repeats}: {len(capture)} views in {total:.1f} s", flush=True)
        spinner.stop()
    figures = {key: float(np.mean([r[key] for r in rows])) for key in rows[0]}
    figures["views"] = int(min(r["views"] for r in rows))
    figures["pose_error_mm_max"] = max(r["pose_error_mm_max"] for r in rows)
    figures["pose_error_deg_max"] = max(r["pose_error_deg_max"] for r in rows)
    print()
    print("| stage | wall time (s) |")
    print("|---|---|")
    for key in ("planning_s", "motion_s", "image_wait_s", "total_s"):
        print(f"| {key[:-2].replace('_', ' ')} | {figures[key]:.2f} |")
    print(
        f"\nviews: {figures['views']}/30; camera pose error max: {figures['pose_error_mm_max']:.3f} mm, "
        f"{figures['pose_error_deg_max']:.4f} deg (recorded FK vs simulator truth)"
    )
    print(
        json.dumps(
            {
                "bench": "capture",
                **{k: round(v, 4) for k, v in figures.items()},
                "repeats": args.repeats,
                "machine": machine(),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
