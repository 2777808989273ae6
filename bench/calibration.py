"""Calibration benchmark: camera and hand-eye calibration in the sim cell against the known truth.

    python bench/calibration.py [--images 5,10,20,40]

Starts the sim bridge (the charuco-board scene; a distorting lens, intrinsics and a camera mount
off the nominal ones, image noise and joint-reading noise: NOISY_CAMERA_PARAMETERS) and the
capture node, whose mount guess is 49 mm and 7.6 deg off (MOUNT_GUESS_XYZ_RPY), as separate
processes, and calls /mira/calibrate_camera once per image count (report only, nothing written).
Each result is compared with the simulator's truth: the mount (position and angle), the
intrinsics (largest error of fx, fy, cx, cy) and the whole lens model (largest distance over the
image between where the truth and the result put the same ray).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from bench_common import machine, private_dds_domain, spin_in_background

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeSpec, ProcessGroup
from mira_common.action_call import run_action
from mira_common.camera import CameraIntrinsics
from mira_common.frames import pose_error
from mira_common.ros_conversions import intrinsics_from_camera_info, transform_from_msg, transform_from_xyz_rpy
from mira_interfaces.action import CalibrateCamera
from mira_perception.calibration.solve import intrinsics_error_px, ray_mapping_error_px
from mira_sim_bridge.tasks.charuco_board import MOUNT_GUESS_XYZ_RPY, NOISY_CAMERA_PARAMETERS


def true_camera() -> tuple[CameraIntrinsics, np.ndarray]:
    P = NOISY_CAMERA_PARAMETERS
    intrinsics = CameraIntrinsics(
        640, 480, P["camera.fx"], P["camera.fy"], P["camera.cx"], P["camera.cy"], tuple(P["camera.distortion"])
    )
    return intrinsics, transform_from_xyz_rpy(P["camera.T_flange_camera_xyz_rpy"])


def calibration_stack(capture_parameters: dict[str, object] | None = None) -> list[NodeSpec]:
    """The noisy sim camera's bridge and a capture node with the wrong mount guess (plus ``capture_parameters``)."""
    params = [config_file("cell.yaml")]
    return [
        NodeSpec(
            "mira_sim_bridge",
            "sim_bridge",
            "sim_bridge",
            parameter_files=params,
            parameters={**NOISY_CAMERA_PARAMETERS, "task.name": "charuco-board"},
        ),
        NodeSpec(
            "mira_perception",
            "capture_node",
            "capture_node",
            parameter_files=params,
            # joint-reading noise: "still" is judged above it
            parameters={
                "T_flange_camera_xyz_rpy": MOUNT_GUESS_XYZ_RPY,
                "settle_position_rad": 1e-4,
                **(capture_parameters or {}),
            },
        ),
    ]


def errors(result: CalibrateCamera.Result) -> dict[str, float]:
    truth, T_truth = true_camera()
    estimate = intrinsics_from_camera_info(result.camera_info)
    position_m, angle_rad = pose_error(transform_from_msg(result.flange_camera), T_truth)
    return {
        "mount_error_mm": position_m * 1e3,
        "mount_error_deg": float(np.degrees(angle_rad)),
        "intrinsics_error_px": intrinsics_error_px(estimate, truth),
        "lens_error_px": ray_mapping_error_px(estimate, truth),
        "reprojection_px": result.hand_eye_rms_px,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", default="5,10,20,40", help="comma-separated viewpoint counts, one calibration each")
    args = parser.parse_args()
    counts = [int(x) for x in args.images.split(",") if x.strip()]
    if not counts or min(counts) < 3:
        parser.error("--images needs counts of at least 3")
    private_dds_domain()  # before any node or rclpy starts
    rows = []
    with ProcessGroup(calibration_stack(), echo=False) as group:
        try:
            group.wait_ready()
        except RuntimeError as exc:
            print(exc, file=sys.stderr)
            return 1
        node, spinner = spin_in_background("bench_calibration")
        for count in counts:
            outcome = run_action(
                node, CalibrateCamera, "/mira/calibrate_camera", CalibrateCamera.Goal(num_images=count), 900.0
            )
            result = outcome.result
            if not outcome.accepted or not result.success:
                print(
                    f"calibration with {count} images failed: {result.message if result else 'refused'}",
                    file=sys.stderr,
                )
                return 1
            rows.append({"images": count, "images_used": int(result.images_used), **errors(result)})
            r = rows[-1]
            print(
                f"{count} images: mount {r['mount_error_mm']:.3f} mm / {r['mount_error_deg']:.4f} deg, "
                f"intrinsics {r['intrinsics_error_px']:.3f} px",
                flush=True,
            )
        spinner.stop()
    print()
    print(
        "| images (used) | mount error (mm) | mount error (deg) | intrinsics error (px) | lens error (px) | reprojection (px) |"
    )
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['images']} ({r['images_used']}) | {r['mount_error_mm']:.3f} | {r['mount_error_deg']:.4f} | "
            f"{r['intrinsics_error_px']:.3f} | {r['lens_error_px']:.3f} | {r['reprojection_px']:.3f} |"
        )
    keys = ("images", "images_used", "mount_error_mm", "mount_error_deg", "intrinsics_error_px", "lens_error_px")
    figures = {key: [round(r[key], 4) if isinstance(r[key], float) else r[key] for r in rows] for key in keys}
    print(json.dumps({"bench": "calibration", **figures, "machine": machine()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
