"""Lens distortion in the camera model, the camera-info file and the ChArUco board."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mira_common.camera import CameraIntrinsics, undistort_image
from mira_common.camera_info_file import camera_info_path, read_camera_info_file, write_camera_info_file
from mira_common.capture_set import CaptureSet
from mira_common.charuco_board import CharucoBoard, detect_board
from mira_common.ros_conversions import intrinsics_from_camera_info, intrinsics_to_camera_info

LENS = CameraIntrinsics(640, 480, 452.0, 449.0, 322.5, 238.0, (-0.12, 0.05, 0.001, -0.0005, 0.0))


def test_projection_through_the_lens_is_opencvs_plumb_bob():
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-0.3, 0.3, (50, 2)), rng.uniform(0.3, 1.0, 50)])
    expected, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), LENS.K, np.array(LENS.distortion))
    np.testing.assert_allclose(LENS.project(points), expected.reshape(-1, 2), atol=1e-9)
    assert not LENS.pinhole().is_distorted and LENS.is_distorted
    assert LENS.scaled(0.5).distortion == LENS.distortion  # normalised coordinates do not scale


def test_bad_distortion_is_refused():
    with pytest.raises(ValueError, match="5 coefficients"):
        CameraIntrinsics(distortion=(0.1, 0.0))
    with pytest.raises(ValueError, match="invalid"):
        CameraIntrinsics(distortion=(float("nan"), 0.0, 0.0, 0.0, 0.0))


def test_undistorted_image_puts_a_point_where_the_pinhole_model_does():
    point = np.array([[0.55, -0.4, 1.0]])  # near a corner, where the lens moves it most
    raw = np.zeros((480, 640), np.uint8)
    u, v = LENS.project(point)[0]
    cv2.circle(raw, (round(u), round(v)), 3, 255, -1)
    pinhole_u, pinhole_v = LENS.pinhole().project(point)[0]
    assert np.hypot(u - pinhole_u, v - pinhole_v) > 5.0  # the lens moves it by pixels
    out = undistort_image(raw, LENS).astype(float)
    ys, xs = np.nonzero(out > 64)
    weights = out[ys, xs]
    centre = np.array([np.average(xs, weights=weights), np.average(ys, weights=weights)])
    assert np.hypot(*(centre - (pinhole_u, pinhole_v))) < 1.0
    assert undistort_image(raw, LENS.pinhole()) is raw  # a pinhole camera's images pass through


def test_camera_info_carries_the_distortion_and_refuses_other_models():
    msg = intrinsics_to_camera_info(LENS)
    assert intrinsics_from_camera_info(msg) == LENS
    msg.distortion_model = "equidistant"
    msg.d = [0.1, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="equidistant"):
        intrinsics_from_camera_info(msg)


def test_camera_info_file_round_trip_and_errors(tmp_path):
    path = write_camera_info_file(tmp_path / "wrist_camera.yaml", LENS, "wrist_camera")
    assert read_camera_info_file(str(path)) == LENS
    assert read_camera_info_file(f"file://{path}") == LENS
    assert "distortion_model: plumb_bob" in path.read_text()
    with pytest.raises(ValueError, match="not a camera-info file"):
        read_camera_info_file(str(tmp_path / "missing.yaml"))
    (tmp_path / "bad.yaml").write_text("image_width: 640\n")
    with pytest.raises(ValueError, match=r"bad\.yaml"):
        read_camera_info_file(str(tmp_path / "bad.yaml"))
    with pytest.raises(ValueError, match="file://"):
        camera_info_path("package://mira/camera.yaml")


def test_a_capture_set_holds_pinhole_images_only():
    images = [np.zeros((480, 640, 3), np.uint8)]
    with pytest.raises(ValueError, match="pinhole"):
        CaptureSet(images, np.eye(4)[None], LENS).validate()
    CaptureSet(images, np.eye(4)[None], LENS.pinhole()).validate()


def test_board_is_detected_in_its_own_image_at_its_corners():
    board = CharucoBoard()
    px = 100
    image = board.image(px_per_square=px)
    detection = detect_board(image, board)
    assert len(detection) == (board.squares_x - 1) * (board.squares_y - 1)
    # pixel centres at integers: a board point (x, y) is at image point (x, y) * px / square - 0.5
    expected = board.corner_points_m()[detection.corner_ids, :2] * px / board.square_m - 0.5
    np.testing.assert_allclose(detection.corners_px, expected, atol=0.2)
    assert len(detect_board(np.full((200, 200, 3), 128, np.uint8), board)) == 0
    T = board.face_up_pose((0.5, 0.0, 0.003))
    w, h = board.size_m
    np.testing.assert_allclose(T @ [w / 2, h / 2, 0, 1], [0.5, 0.0, 0.003, 1], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)  # z into the table
    with pytest.raises(ValueError, match="marker_m"):
        CharucoBoard(marker_m=0.05)
