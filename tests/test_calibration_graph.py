"""Camera and hand-eye calibration in the sim cell, end to end: ``calibrate_camera`` as a user runs
it against the bridge (a distorting lens, intrinsics and mount off nominal, image and joint
noise) and a capture node whose mount guess is 49 mm and 7.6 deg off; then a cell started on
the files it wrote (the camera's camera_info_url, the capture node's hand-eye parameter file)
captures at the true camera poses, in undistorted images."""

from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest
from bench_modules import bench_module
from geometry_msgs.msg import PoseStamped
from graph_client import TopicRecorder, start_graph

from mira_bringup.executables import config_file, resolve_executable
from mira_bringup.processes import NodeSpec
from mira_common.action_call import run_action
from mira_common.charuco_board import detect_board
from mira_common.frames import invert_transform, pose_error
from mira_common.ros_conversions import capture_set_from_msg, time_from_msg, transform_from_msg
from mira_interfaces.action import CalibrateCamera, Capture
from mira_perception.calibration.files import CAMERA_INFO_FILE, HAND_EYE_FILE, REPORT_FILE
from mira_sim_bridge.tasks.charuco_board import BOARD, NOISY_CAMERA_PARAMETERS, T_BASE_BOARD

pytestmark = pytest.mark.graph

# What a calibration from 8-12 noisy images is held to (bench/calibration.py measures the 20-image
# figures); the mount guess it starts from is 49 mm and 7.6 deg off.
MOUNT_TOLERANCE_MM = 2.0
MOUNT_TOLERANCE_DEG = 0.3


@pytest.fixture(scope="module")
def calibration_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("calibration")


def run_calibrate_camera(*args: str) -> tuple[int, dict | None, str]:
    run = subprocess.run(
        [str(resolve_executable("mira_perception", "calibrate_camera")), *args],
        capture_output=True,
        text=True,
        timeout=600,
        env=os.environ.copy(),
    )
    records = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    return run.returncode, (records[-1] if records else None), run.stdout + run.stderr


def test_calibration_recovers_the_true_camera_from_a_wrong_guess(client_node, calibration_dir):
    (calibration_dir / HAND_EYE_FILE).write_text("# an older calibration\n")
    with bench_module("calibration") as bench:
        group = start_graph(bench.calibration_stack({"calibration.directory": str(calibration_dir)}))
        try:
            code, record, output = run_calibrate_camera("--images", "12", "--json")
            assert code == 0 and record is not None and record["success"], output
            # the same answer through the action, for the truth comparison (report only)
            outcome = run_action(
                client_node, CalibrateCamera, "/mira/calibrate_camera", CalibrateCamera.Goal(num_images=8), 300.0
            )
        finally:
            group.stop()
        assert outcome.accepted and outcome.result.success, outcome.result.message
        assert not outcome.result.written_files  # write was false
        errors = bench.errors(outcome.result)
    print(output)
    assert record["images_used"] >= 8, output
    assert errors["mount_error_mm"] < MOUNT_TOLERANCE_MM, errors
    assert errors["mount_error_deg"] < MOUNT_TOLERANCE_DEG, errors
    assert errors["intrinsics_error_px"] < 2.0, errors
    assert record["hand_eye_rms_px"] < 0.5, record
    assert abs(record["board_surface_z_m"] - T_BASE_BOARD[2, 3]) < 0.002, record
    assert "from its configured height" in record["message"] and "CHECK" not in record["message"]
    for name in (CAMERA_INFO_FILE, HAND_EYE_FILE, REPORT_FILE):
        assert str(calibration_dir / name) in record["written_files"]
    kept = list((calibration_dir / "previous").glob(f"*/{HAND_EYE_FILE}"))
    assert len(kept) == 1 and kept[0].read_text() == "# an older calibration\n"  # the old one is kept beside
    report = json.loads((calibration_dir / REPORT_FILE).read_text())
    assert sum(view["used"] for view in report["views"]) == record["images_used"]


def test_a_cell_on_the_calibration_captures_true_poses_in_undistorted_images(client_node, calibration_dir):
    if not (calibration_dir / CAMERA_INFO_FILE).exists():
        pytest.fail("the calibration test above wrote no calibration")
    params = [config_file("cell.yaml")]
    bridge = NodeSpec(
        "mira_sim_bridge",
        "sim_bridge",
        "sim_bridge",
        parameter_files=params,
        parameters={
            **NOISY_CAMERA_PARAMETERS,
            "task.name": "charuco-board",
            "camera.camera_info_url": f"file://{calibration_dir / CAMERA_INFO_FILE}",
        },
    )
    capture_node = NodeSpec(
        "mira_perception",
        "capture_node",
        "capture_node",
        parameter_files=[*params, calibration_dir / HAND_EYE_FILE],  # as `stack real` loads it
        parameters={"settle_position_rad": 1e-4},
    )
    group = start_graph([bridge, capture_node])
    try:
        truth = TopicRecorder(client_node, PoseStamped, "/mira_sim/true_camera_pose", depth=1000)
        outcome = run_action(client_node, Capture, "/mira/capture", Capture.Goal(num_views=8), 180.0)
        truth.close()
    finally:
        group.stop()
    assert outcome.accepted and outcome.result.success, outcome.result.message
    capture = capture_set_from_msg(outcome.result.capture_set)
    assert not capture.intrinsics.is_distorted  # the images are pinhole now
    stamps = np.array([time_from_msg(m.header.stamp) for m in truth.messages])
    corner_errors = []
    for image, T_base_camera, stamp in zip(capture.images, capture.T_base_camera, capture.stamps_s):
        T_true = transform_from_msg(truth.messages[int(np.argmin(np.abs(stamps - stamp)))].pose)
        position_m, angle_rad = pose_error(T_base_camera, T_true)
        # the captured pose carries the calibration's own mount error (plus the joint noise)
        error_mm, error_deg = 1e3 * position_m, np.degrees(angle_rad)
        assert error_mm < MOUNT_TOLERANCE_MM and error_deg < MOUNT_TOLERANCE_DEG, (error_mm, error_deg)
        detection = detect_board(image, BOARD)
        if len(detection) < 8:
            continue
        corners = np.column_stack([BOARD.corner_points_m(), np.ones(len(BOARD.corner_points_m()))])
        in_camera = (invert_transform(T_base_camera) @ T_BASE_BOARD @ corners.T).T[:, :3]
        expected = capture.intrinsics.project(in_camera)[detection.corner_ids]
        corner_errors.append(np.linalg.norm(expected - detection.corners_px, axis=1))
    assert len(corner_errors) >= 4, "the board was seen in too few captured views"
    errors = np.concatenate(corner_errors)
    # Undistorted with the calibrated lens, board corners sit where the pinhole model and the
    # recorded pose put them (through the raw lens they would be off by pixels near the edges).
    assert np.median(errors) < 0.6 and errors.max() < 2.0, (np.median(errors), errors.max())
