import numpy as np
import pytest

from mira_common import frames as F
from mira_common.camera import CameraIntrinsics
from mira_common.capture_set import CaptureSet
from mira_common.ros_conversions import (
    capture_set_from_msg,
    capture_set_to_msg,
    depth_to_msg,
    image_from_msg,
    pose_to_msg,
    rgb_to_msg,
    time_from_msg,
    time_to_msg,
    transform_from_msg,
)


def small_capture(n: int = 3) -> CaptureSet:
    rng = np.random.default_rng(0)
    k = CameraIntrinsics(width=32, height=24, fx=30, fy=30, cx=16, cy=12)
    images = [rng.integers(0, 255, (24, 32, 3), dtype=np.uint8) for _ in range(n)]
    poses = np.stack([F.make_transform(F.rotation_from_rpy(0.1 * i, 0.2, 0.3), (i, 0.5, 0.4)) for i in range(n)])
    return CaptureSet(images, poses, k, rng.normal(size=(n, 6)), np.arange(n) + 100.25)


def test_capture_set_round_trips_through_disk(tmp_path):
    cap = small_capture()
    cap.save(tmp_path / "scene")
    cap.save(tmp_path / "scene")  # overwriting is atomic too
    back = CaptureSet.load(tmp_path / "scene")
    assert len(back) == 3 and back.intrinsics == cap.intrinsics
    for a, b in zip(cap.images, back.images):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(back.T_base_camera, cap.T_base_camera)
    np.testing.assert_allclose(back.joint_positions, cap.joint_positions)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene"]


def test_capture_set_validation_names_the_problem():
    cap = small_capture()
    cap.validate()
    cap.T_base_camera[1, 0, 3] = np.nan
    with pytest.raises(ValueError, match=r"views \[1\]"):
        cap.validate()
    with pytest.raises(ValueError, match="empty"):
        CaptureSet([], np.zeros((0, 4, 4)), cap.intrinsics).validate()
    wrong = small_capture()
    wrong.images[2] = np.zeros((10, 10, 3), np.uint8)
    with pytest.raises(ValueError, match="view 2"):
        wrong.validate()


def test_messages_round_trip():
    cap = small_capture()
    back = capture_set_from_msg(capture_set_to_msg(cap))
    np.testing.assert_allclose(back.T_base_camera, cap.T_base_camera, atol=1e-9)
    np.testing.assert_array_equal(back.images[1], cap.images[1])
    np.testing.assert_allclose(back.stamps_s, cap.stamps_s, atol=1e-9)
    depth = np.random.default_rng(1).random((5, 7)).astype(np.float32)
    np.testing.assert_array_equal(image_from_msg(depth_to_msg(depth)), depth)
    assert image_from_msg(rgb_to_msg(cap.images[0])).shape == (24, 32, 3)
    assert abs(time_from_msg(time_to_msg(1234.999999999)) - 1234.999999999) < 1e-8
    T = cap.T_base_camera[2]
    np.testing.assert_allclose(transform_from_msg(pose_to_msg(T)), T, atol=1e-12)
    bad = pose_to_msg(T)
    bad.orientation.w = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        transform_from_msg(bad)
