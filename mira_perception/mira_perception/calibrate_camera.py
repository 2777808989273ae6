"""``ros2 run mira_perception calibrate_camera``: calibrate the wrist camera against the running graph.

Sends a ``/mira/calibrate_camera`` goal to the capture node (the ChArUco board must lie where
its ``calibration.*`` parameters say, roughly), prints each image as it is taken and the result,
and by default writes it to the cell's calibration directory (see docs/real_cell.md for what
to point at it). Exits 0 only when the calibration succeeded.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import rclpy
from rclpy.utilities import remove_ros_args

from mira_common.action_call import run_action
from mira_common.frames import rpy_from_rotation
from mira_common.node_runner import node_in_background
from mira_common.ros_conversions import intrinsics_from_camera_info, transform_from_msg
from mira_interfaces.action import CalibrateCamera


def main(argv: list[str] | None = None) -> int:
    args_in = remove_ros_args(sys.argv if argv is None else argv)[1:]
    parser = argparse.ArgumentParser(prog="calibrate_camera", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--images", type=int, default=0, help="viewpoints to take (0: the node's calibration.num_images)"
    )
    parser.add_argument("--no-write", action="store_true", help="report only; leave the calibration directory alone")
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds to wait for the calibration")
    parser.add_argument("--json", action="store_true", help="also print the result as one JSON line")
    args = parser.parse_args(args_in)
    if args.images < 0:
        parser.error("--images must not be negative")
    try:
        with node_in_background(lambda: rclpy.create_node("calibrate_camera"), argv) as node:
            return run_calibration(node, args)
    except KeyboardInterrupt:
        print("calibrate_camera: interrupted; the calibration was asked to cancel (the arm stops)", file=sys.stderr)
        return 130


def result_record(r: CalibrateCamera.Result) -> dict:
    k = intrinsics_from_camera_info(r.camera_info) if r.success else None
    T = transform_from_msg(r.flange_camera) if r.success else None
    return {
        "success": bool(r.success),
        "message": r.message,
        "failure_reason": r.failure_reason,
        "images_used": int(r.images_used),
        "intrinsics": None if k is None else {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy},
        "distortion_plumb_bob": None if k is None else list(k.distortion),
        "T_flange_camera_xyz_rpy": None if T is None else [*T[:3, 3].tolist(), *rpy_from_rotation(T[:3, :3])],
        "intrinsics_rms_px": r.intrinsics_rms_px,
        "hand_eye_rms_px": r.hand_eye_rms_px,
        "method_spread_mm": r.method_spread_mm,
        "method_spread_deg": r.method_spread_deg,
        "board_surface_z_m": r.board_surface_z_m,
        "board_tilt_deg": r.board_tilt_deg,
        "written_files": list(r.written_files),
    }


def run_calibration(node, args: argparse.Namespace) -> int:
    last_stage = [""]

    def show(fb, handle) -> None:  # one line per image taken, and one per stage after the moves
        if fb.stage == "imaging" and fb.corners_seen:
            print(f"[calibrate] image {fb.images_done + 1}/{fb.images_total}: {fb.corners_seen} corners", flush=True)
        elif fb.stage in ("planning", "solving", "writing") and fb.stage != last_stage[0]:
            print(f"[calibrate] {fb.stage}", flush=True)
        last_stage[0] = fb.stage

    goal = CalibrateCamera.Goal(num_images=args.images, write=not args.no_write)
    try:
        outcome = run_action(node, CalibrateCamera, "/mira/calibrate_camera", goal, args.timeout, show)
    except TimeoutError as exc:
        print(f"\ncalibration: FAILURE - {exc}", flush=True)
        return 1
    if not outcome.accepted:
        print(
            "calibrate_camera: the capture node refused the goal (a capture or calibration running?)", file=sys.stderr
        )
        return 1
    r = outcome.result
    print()
    print(f"calibration: {'SUCCESS' if r.success else 'FAILURE'} - {r.message}")
    record = result_record(r)
    if r.success:
        k = record["intrinsics"]
        print(f"  intrinsics: fx {k['fx']:.2f} fy {k['fy']:.2f} cx {k['cx']:.2f} cy {k['cy']:.2f} px")
        print(f"  distortion (k1 k2 p1 p2 k3): {np.round(record['distortion_plumb_bob'], 5).tolist()}")
        xyz_rpy = record["T_flange_camera_xyz_rpy"]
        print(f"  T_flange_camera_xyz_rpy: {np.round(xyz_rpy, 5).tolist()}")
        print(f"  board surface at z = {r.board_surface_z_m:.4f} m, tilted {r.board_tilt_deg:.3f} deg")
        for path in r.written_files:
            print(f"  wrote {path}")
    for reason in r.views_skipped:
        print(f"  skipped {reason}")
    if args.json:
        print(json.dumps(record), flush=True)
    return 0 if r.success else 1


if __name__ == "__main__":
    sys.exit(main())
