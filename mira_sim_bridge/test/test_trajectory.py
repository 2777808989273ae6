import numpy as np
import pytest

from mira_common.ur5 import UR5_JOINT_NAMES, UR5Model
from mira_sim_bridge.trajectory import JointLimits, TrajectoryRejected, plan_trajectory

MODEL = UR5Model()
LIMITS = JointLimits(MODEL.lower_limits, MODEL.upper_limits, MODEL.velocity_limits)
Q0 = np.zeros(6)


def plan(names=UR5_JOINT_NAMES, times=(1.0, 2.0), positions=None, velocities=None):
    positions = positions if positions is not None else [[0.1] * 6, [0.2] * 6]
    return plan_trajectory(names, times, positions, velocities, UR5_JOINT_NAMES, LIMITS, Q0, 10.0)


def test_linear_plan_interpolates_and_holds_the_end():
    p = plan()
    q, _ = p.sample(10.5)
    np.testing.assert_allclose(q, 0.05)
    np.testing.assert_allclose(p.sample(100.0)[0], 0.2)
    assert p.end_time_s == 12.0


def test_joint_order_follows_the_message_names():
    names = list(reversed(UR5_JOINT_NAMES))
    p = plan(names=names, positions=[[0.1, 0, 0, 0, 0, 0], [0.2, 0, 0, 0, 0, 0]])
    np.testing.assert_allclose(p.final_positions, [0, 0, 0, 0, 0, 0.2])


def test_cubic_plan_passes_through_knots_with_given_velocities():
    p = plan(velocities=[[0.1] * 6, [0.0] * 6])
    np.testing.assert_allclose(p.sample(11.0)[0], 0.1, atol=1e-12)
    np.testing.assert_allclose(p.sample(11.0)[1], 0.1, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "reason"),
    [
        ({"names": [*UR5_JOINT_NAMES[:5], "gripper"]}, "unknown joints"),
        ({"names": UR5_JOINT_NAMES[:5], "positions": [[0.1] * 5, [0.2] * 5]}, "missing"),
        ({"positions": [[0.1] * 6, [np.nan] * 6]}, "NaN"),
        ({"times": (1.0, 1.0)}, "strictly increasing"),
        ({"times": (2.0, 1.0)}, "strictly increasing"),
        ({"positions": [[0.1] * 6, [0.2, 0, 4.0, 0, 0, 0]]}, "outside its limits"),
        ({"times": (0.01, 2.0)}, "rad/s"),
        ({"velocities": [[9.0] * 6, [0.0] * 6]}, "velocity"),
        ({"times": (0.0, 1.0)}, "current position"),
    ],
)
def test_invalid_trajectories_are_rejected_with_the_reason(kwargs, reason):
    with pytest.raises(TrajectoryRejected, match=reason):
        plan(**kwargs)
