"""The calibration solve, its viewpoints and its files, on synthetic views with known truth."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from mira_common.camera import CameraIntrinsics
from mira_common.camera_info_file import read_camera_info_file
from mira_common.charuco_board import BoardDetection, CharucoBoard
from mira_common.frames import invert_transform, make_transform, pose_error, rotation_from_rpy
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model
from mira_perception.calibration.files import HAND_EYE_FILE, write_calibration, xyz_rpy
from mira_perception.calibration.solve import (
    CalibrationFailed,
    CalibrationView,
    calibrate,
    intrinsics_error_px,
    ray_mapping_error_px,
)
from mira_perception.calibration.viewpoints import calibration_viewpoints, joints_for_viewpoint

BOARD = CharucoBoard()
T_BASE_BOARD = BOARD.face_up_pose((0.5, 0.0, 0.003))
LENS = CameraIntrinsics(640, 480, 452.0, 449.0, 322.5, 238.0, (-0.12, 0.05, 0.001, -0.0005, 0.0))
T_FLANGE_CAMERA = make_transform(rotation_from_rpy(0.01, -0.02, 0.03), [0.002, -0.098, 0.004])


def synthetic_views(count: int, pixel_noise: float, seed: int = 0) -> list[CalibrationView]:
    """Views from calibration_viewpoints of the nominal camera, imaged by LENS on T_FLANGE_CAMERA."""
    rng = np.random.default_rng(seed)
    corners = np.column_stack([BOARD.corner_points_m(), np.ones(len(BOARD.corner_points_m()))])
    views = []
    for T_base_camera in calibration_viewpoints(BOARD, T_BASE_BOARD, CameraIntrinsics(), count):
        T_base_flange = T_base_camera @ invert_transform(T_FLANGE_CAMERA)
        in_camera = (invert_transform(T_base_camera) @ T_BASE_BOARD @ corners.T).T[:, :3]
        uv = LENS.project(in_camera) + rng.normal(0.0, pixel_noise, (len(corners), 2))
        seen = (uv[:, 0] > 0) & (uv[:, 0] < 640) & (uv[:, 1] > 0) & (uv[:, 1] < 480)
        views.append(CalibrationView(BoardDetection(np.flatnonzero(seen), uv[seen]), T_base_flange))
    return views


def test_calibration_recovers_the_lens_and_the_mount():
    result = calibrate(synthetic_views(20, pixel_noise=0.15), BOARD, 640, 480)
    position_m, angle_rad = pose_error(result.T_flange_camera, T_FLANGE_CAMERA)
    assert position_m < 1e-3 and np.degrees(angle_rad) < 0.1, (position_m, np.degrees(angle_rad))
    assert intrinsics_error_px(result.intrinsics, LENS) < 0.5
    assert ray_mapping_error_px(result.intrinsics, LENS) < 2.0
    assert pose_error(result.T_base_board, T_BASE_BOARD)[0] < 1e-3
    assert 0.1 < result.hand_eye_rms_px < 0.3  # the noise put in, about sqrt(2) x 0.15
    assert result.views_used == 20 and result.used_view_indices == list(range(20))


def test_noise_free_views_give_the_truth_exactly():
    result = calibrate(synthetic_views(12, pixel_noise=0.0), BOARD, 640, 480)
    position_m, angle_rad = pose_error(result.T_flange_camera, T_FLANGE_CAMERA)
    assert position_m < 1e-6 and angle_rad < 1e-6
    assert intrinsics_error_px(result.intrinsics, LENS) < 1e-3


def test_views_with_few_corners_are_skipped_and_too_few_views_fail():
    views = synthetic_views(6, pixel_noise=0.1)
    views[2] = CalibrationView(
        BoardDetection(views[2].detection.corner_ids[:5], views[2].detection.corners_px[:5]), views[2].T_base_flange
    )
    result = calibrate(views, BOARD, 640, 480)
    assert result.views_used == 5 and 2 not in result.used_view_indices
    assert "view 2: 5 board corners" in result.views_skipped[0]
    with pytest.raises(CalibrationFailed, match="at least 3"):
        calibrate(views[:2], BOARD, 640, 480)


def test_viewpoints_see_the_board_from_spread_out_poses():
    poses = calibration_viewpoints(BOARD, T_BASE_BOARD, CameraIntrinsics(), 20)
    assert len(poses) == 20
    axes = np.array([T[:3, 2] for T in poses])
    tilts = np.degrees(np.arccos(-axes[:, 2]))
    assert tilts.min() < 20.0 and tilts.max() > 35.0  # views from above and from the side
    rotations = [pose_error(a, b)[1] for a in poses for b in poses]
    assert np.degrees(max(rotations)) > 60.0  # the hand-eye solve needs rotations about several axes


def test_every_viewpoint_is_reached_by_unwinding_the_wrist():
    model = UR5Model()
    poses = calibration_viewpoints(BOARD, T_BASE_BOARD, CameraIntrinsics(), 40)
    q = HOME_JOINT_POSITIONS.copy()
    reached = 0
    for T in poses:
        q_view, _ = joints_for_viewpoint(model, T, q, T_FLANGE_CAMERA, lambda q_: "")
        if q_view is not None:
            np.testing.assert_allclose(model.fk(q_view, T_FLANGE_CAMERA), T, atol=1e-4)
            q, reached = q_view, reached + 1
    assert reached == 40


def test_calibration_files_are_written_and_the_old_ones_kept(tmp_path):
    views = synthetic_views(8, pixel_noise=0.1)
    result = calibrate(views, BOARD, 640, 480)
    images = [np.zeros((480, 640, 3), np.uint8)] * len(views)
    joints = [np.zeros(6)] * len(views)
    corners = [len(v.detection) for v in views]
    write_calibration(tmp_path, result, BOARD, images, joints, corners)
    first = (tmp_path / HAND_EYE_FILE).read_text()
    written = write_calibration(tmp_path, result, BOARD, images, joints, corners)
    assert {p.name for p in written} == {"wrist_camera.yaml", "hand_eye.yaml", "calibration.json", "images"}
    (previous,) = (tmp_path / "previous").iterdir()
    assert (previous / HAND_EYE_FILE).read_text() == first and (previous / "images").is_dir()
    assert read_camera_info_file(str(tmp_path / "wrist_camera.yaml")) == result.intrinsics
    parameters = yaml.safe_load((tmp_path / HAND_EYE_FILE).read_text())
    np.testing.assert_allclose(
        parameters["capture_node"]["ros__parameters"]["T_flange_camera_xyz_rpy"], xyz_rpy(result.T_flange_camera)
    )
    report = json.loads((tmp_path / "calibration.json").read_text())
    assert report["images_used"] == 8 and len(report["views"]) == 8
