import numpy as np
import pytest

from mira_common.cell_geometry import DEFAULT_T_FLANGE_CAMERA
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model
from mira_perception.capture_path import CirclePath, UnreachablePath, plan_capture

MODEL = UR5Model()


def test_default_circle_is_fully_reachable_looking_at_the_centre():
    path = CirclePath()
    plan = plan_capture(path, MODEL, DEFAULT_T_FLANGE_CAMERA, HOME_JOINT_POSITIONS)
    assert sorted(plan.order) == list(range(30))
    for q, target in zip(plan.joint_positions, plan.T_base_camera_targets):
        T = MODEL.fk(q, DEFAULT_T_FLANGE_CAMERA)
        np.testing.assert_allclose(T[:3, 3], target[:3, 3], atol=1e-4)
        to_centre = np.array(path.center_m) - T[:3, 3]
        assert np.degrees(np.arccos(T[:3, 2] @ to_centre / np.linalg.norm(to_centre))) < 0.05
        assert MODEL.within_limits(q)
    # Neighbouring views are close in joint space (no wrist unwinds between photos).
    assert plan.max_joint_step_rad < 1.0
    # Visiting order goes around the circle.
    steps = np.diff(plan.order) % 30
    assert np.all(steps == steps[0]) and steps[0] in (1, 29)


def test_unreachable_poses_are_named_with_a_reason():
    with pytest.raises(UnreachablePath) as err:
        plan_capture(CirclePath(radius_m=0.6), MODEL, DEFAULT_T_FLANGE_CAMERA, HOME_JOINT_POSITIONS)
    assert err.value.failures and all(f.reason for f in err.value.failures)
    assert "beyond reach" in str(err.value) and "view 0" in str(err.value)
    with pytest.raises(UnreachablePath, match="below the table clearance"):
        plan_capture(CirclePath(height_m=0.02), MODEL, DEFAULT_T_FLANGE_CAMERA, HOME_JOINT_POSITIONS)
    with pytest.raises(UnreachablePath, match="above the table"):
        plan_capture(CirclePath(height_m=0.15), MODEL, DEFAULT_T_FLANGE_CAMERA, HOME_JOINT_POSITIONS)


def test_bad_parameters_raise_value_errors():
    for path in (CirclePath(num_views=0), CirclePath(radius_m=-0.1), CirclePath(height_m=float("nan"))):
        with pytest.raises(ValueError):
            plan_capture(path, MODEL, DEFAULT_T_FLANGE_CAMERA, HOME_JOINT_POSITIONS)
