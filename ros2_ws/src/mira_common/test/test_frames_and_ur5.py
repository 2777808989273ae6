import numpy as np
import pytest

from mira_common import frames as F
from mira_common.cell_geometry import DEFAULT_T_FLANGE_CAMERA
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model


@pytest.fixture(scope="module")
def model() -> UR5Model:
    return UR5Model()


def test_quaternion_and_rpy_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        rpy = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi])
        R = F.rotation_from_rpy(*rpy)
        np.testing.assert_allclose(F.rotation_from_rpy(*F.rpy_from_rotation(R)), R, atol=1e-9)
        np.testing.assert_allclose(F.rotation_from_quat_xyzw(F.quat_xyzw_from_rotation(R)), R, atol=1e-9)
    T = F.make_transform(F.rotation_z(0.3), (1, 2, 3))
    np.testing.assert_allclose(F.invert_transform(T) @ T, np.eye(4), atol=1e-12)


def test_tilt_and_twist_split_a_swing_after_a_turn_about_z():
    rng = np.random.default_rng(0)
    for _ in range(20):
        tilt, twist = rng.uniform(0.0, 1.4), rng.uniform(-3.1, 3.1)
        heading = rng.uniform(-np.pi, np.pi)
        swing = F.rotation_about_axis([np.cos(heading), np.sin(heading), 0.0], tilt)
        assert F.tilt_and_twist(swing @ F.rotation_z(twist)) == pytest.approx((tilt, twist), abs=1e-9)
    # a pure turn about z has no tilt; a pure swing no twist
    assert F.tilt_and_twist(F.rotation_z(0.3)) == pytest.approx((0.0, 0.3))
    assert F.tilt_and_twist(F.rotation_x(-0.4)) == pytest.approx((0.4, 0.0))


def test_carried_pose_and_turn_about_a_point():
    T_part = F.make_transform(F.rotation_from_rpy(0.2, -0.1, 0.7), [0.5, 0.1, 0.05])
    T_pick = F.make_transform(F.rotation_from_rpy(3.0, 0.1, 0.2), [0.51, 0.12, 0.08])
    assert np.allclose(F.carried_pose(T_pick, T_pick, T_part), T_part)  # not moved, not moving
    T_place = F.make_transform(F.rotation_z(0.5), [0.1, 0.0, 0.2]) @ T_pick
    carried = F.carried_pose(T_pick, T_place, T_part)
    # the part keeps its pose relative to the tip
    assert np.allclose(F.invert_transform(T_place) @ carried, F.invert_transform(T_pick) @ T_part)
    R, point = F.rotation_x(0.3), T_pick[:3, 3]
    turned = F.rotated_about_point(T_pick, R, point)
    assert np.allclose(turned[:3, 3], point) and np.allclose(turned[:3, :3], R @ T_pick[:3, :3])


def test_look_at_points_the_optical_axis_at_the_target():
    eye, target = np.array([0.7, 0.1, 0.4]), np.array([0.5, 0.0, 0.0])
    R = F.look_at_rotation(eye, target)
    np.testing.assert_allclose(R[:, 2], (target - eye) / np.linalg.norm(target - eye), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    assert R[2, 1] < 0  # image "down" (y) points downwards in the world


def test_ik_reaches_fk_targets_and_respects_limits(model):
    rng = np.random.default_rng(1)
    for _ in range(20):
        q_true = HOME_JOINT_POSITIONS + rng.uniform(-0.4, 0.4, 6)
        target = model.fk(q_true, DEFAULT_T_FLANGE_CAMERA)
        sol = model.solve_ik(target, HOME_JOINT_POSITIONS, DEFAULT_T_FLANGE_CAMERA)
        assert sol.success, sol.message
        pos, rot = F.pose_error(model.fk(sol.q, DEFAULT_T_FLANGE_CAMERA), target)
        assert pos < 1e-4 and rot < 1e-3
        assert model.within_limits(sol.q)


def test_free_roll_ik_matches_axis_and_position_only(model):
    target = model.fk(HOME_JOINT_POSITIONS + 0.2) @ F.make_transform(F.rotation_z(1.0), (0, 0, 0))
    sol = model.solve_ik(target, HOME_JOINT_POSITIONS, free_roll=True)
    assert sol.success
    T = model.fk(sol.q)
    np.testing.assert_allclose(T[:3, 3], target[:3, 3], atol=1e-4)
    np.testing.assert_allclose(T[:3, 2], target[:3, 2], atol=1e-3)


def test_unreachable_pose_is_reported_not_faked(model):
    target = F.make_transform(np.eye(3), (2.0, 0.0, 0.3))  # 2 m away; the UR5 reaches ~0.85 m
    sol = model.solve_ik(target, HOME_JOINT_POSITIONS)
    assert not sol.success
    assert "reach" in sol.message or "limits" in sol.message
    nan_target = np.full((4, 4), np.nan)
    assert not model.solve_ik(nan_target, HOME_JOINT_POSITIONS).success
