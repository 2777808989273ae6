"""The shared waypoints -> joint paths planner: straight lines stay straight, joint goals are sane
and nearest the start, an impossible primitive is refused whole with the waypoint's name, and a
cup-turned alternative is taken when the unturned primitive is refused."""

from __future__ import annotations

import numpy as np
import pytest

from mira_common.cell_geometry import DEFAULT_T_FLANGE_TIP
from mira_common.frames import make_transform, rotation_from_rpy
from mira_common.primitive_planning import (
    PrimitivePlanner,
    PrimitivePlanningError,
    interpolate_pose,
    solve_primitive,
    straight_line_poses,
)
from mira_common.suction_primitive import cup_turned_primitives, plan_suction_primitive
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model

MODEL = UR5Model()
R_DOWN = MODEL.fk(HOME_JOINT_POSITIONS, DEFAULT_T_FLANGE_TIP)[:3, :3]


def tip(xyz, tilt_rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    return make_transform(rotation_from_rpy(*tilt_rpy) @ R_DOWN, xyz)


def test_straight_line_poses_end_exactly_and_respect_the_step():
    T0, T1 = tip((0.4, -0.1, 0.2)), tip((0.5, 0.05, 0.1), (0.3, 0.0, 0.0))
    poses = straight_line_poses(T0, T1, 0.01, 0.05)
    np.testing.assert_allclose(poses[-1], T1, atol=1e-9)
    steps = np.diff(np.array([T0[:3, 3]] + [T[:3, 3] for T in poses]), axis=0)
    assert np.linalg.norm(steps, axis=1).max() <= 0.01 + 1e-9
    np.testing.assert_allclose(interpolate_pose(T0, T1, 0.0), T0, atol=1e-9)


def test_solved_primitive_follows_the_tip_lines_and_is_sane():
    pick, place = tip((0.45, -0.15, 0.05), (0.4, 0.2, 0.0)), tip((0.55, 0.2, 0.08), (-0.3, 0.3, 0.0))
    waypoints = plan_suction_primitive(pick, place)
    plan = solve_primitive(MODEL, waypoints, HOME_JOINT_POSITIONS, DEFAULT_T_FLANGE_TIP)
    planner = PrimitivePlanner(MODEL, DEFAULT_T_FLANGE_TIP)
    assert len(plan.paths) == len(waypoints)
    T_prev = MODEL.fk(HOME_JOINT_POSITIONS, DEFAULT_T_FLANGE_TIP)
    q_prev = HOME_JOINT_POSITIONS
    for waypoint, path in zip(waypoints, plan.paths):
        # Every configuration reaches the waypoint line and passes the sanity checks.
        for q in path:
            assert planner.configuration_problem(q) == ""
        np.testing.assert_allclose(MODEL.fk(path[-1], DEFAULT_T_FLANGE_TIP), waypoint.T_base_tip, atol=1e-4)
        if waypoint.linear:
            assert len(path) >= int(np.linalg.norm(waypoint.T_base_tip[:3, 3] - T_prev[:3, 3]) / 0.01)
            a, b = T_prev[:3, 3], waypoint.T_base_tip[:3, 3]
            for q in path:  # on the segment
                x = MODEL.fk(q, DEFAULT_T_FLANGE_TIP)[:3, 3]
                s = np.clip(np.dot(x - a, b - a) / np.dot(b - a, b - a), 0, 1)
                assert np.linalg.norm(x - (a + s * (b - a))) < 1e-4
            assert np.abs(np.diff(np.vstack([q_prev, path]), axis=0)).max() <= 0.3
        else:
            assert len(path) == 1
        T_prev, q_prev = waypoint.T_base_tip, path[-1]


def test_joint_goal_prefers_the_solution_nearest_the_start():
    planner = PrimitivePlanner(MODEL, DEFAULT_T_FLANGE_TIP)
    target = tip((0.5, 0.1, 0.15))
    q_near, _ = planner.solve_joint_goal(target, HOME_JOINT_POSITIONS)
    # Starting half a turn of wrist 3 away, the answer is the wrapped one near that start.
    q_start = HOME_JOINT_POSITIONS + np.array([0, 0, 0, 0, 0, 2 * np.pi])
    q_far, _ = planner.solve_joint_goal(target, q_start)
    assert np.abs(q_far - q_start).max() < np.pi
    np.testing.assert_allclose(MODEL.fk(q_far, DEFAULT_T_FLANGE_TIP), MODEL.fk(q_near, DEFAULT_T_FLANGE_TIP), atol=1e-4)


@pytest.mark.parametrize(
    "pick, place, where",
    [
        (tip((0.45, 0.0, 0.05)), tip((1.2, 0.0, 0.05)), "transfer"),  # place out of reach
        (tip((0.45, 0.0, 0.05)), tip((0.5, 0.1, -0.25)), "pre_place"),  # the wrist would go under the table
    ],
)
def test_impossible_primitive_is_refused_with_the_waypoint(pick, place, where):
    with pytest.raises(PrimitivePlanningError) as info:
        solve_primitive(MODEL, plan_suction_primitive(pick, place), HOME_JOINT_POSITIONS, DEFAULT_T_FLANGE_TIP)
    assert info.value.waypoint == where and str(info.value).startswith(f"waypoint '{where}'")


def test_configuration_checks_catch_bad_arm_poses():
    planner = PrimitivePlanner(MODEL, DEFAULT_T_FLANGE_TIP)
    assert planner.configuration_problem(HOME_JOINT_POSITIONS) == ""
    assert "shoulder" in planner.configuration_problem(HOME_JOINT_POSITIONS + np.array([0, 2.2, 0, 0, 0, 0]))
    assert "elbow" in planner.configuration_problem(HOME_JOINT_POSITIONS * np.array([1, 1, -1, 1, 1, 1]))


# Out-of-distribution test seed 13 of the pickrelief-mask-600 evaluation (2026-12-21): the policy's
# answers, and the arm where the capture leaves it (the circle's last view from home).
SEED13_PICK = np.array(
    [
        [0.0, 0.809017, -0.587785, 0.414999],
        [1.0, 0.0, 0.0, 0.1875],
        [0.0, -0.587785, -0.809017, 0.074403],
        [0, 0, 0, 1.0],
    ]
)
SEED13_PLACE = np.array(
    [
        [-0.189854, -0.931914, -0.309017, 0.545841],
        [-0.828992, -0.016481, 0.559017, -0.032237],
        [-0.526049, 0.362304, -0.769421, 0.09342],
        [0, 0, 0, 1.0],
    ]
)
AFTER_CAPTURE = np.array([0.261, -2.141, 2.185, -1.892, -2.062, -0.27])


def test_a_cup_turn_rescues_a_primitive_refused_for_a_wrist_swing():
    planner = PrimitivePlanner(MODEL, DEFAULT_T_FLANGE_TIP)
    alternatives = cup_turned_primitives(SEED13_PICK, SEED13_PLACE)
    with pytest.raises(PrimitivePlanningError, match="swings joint 4"):
        planner.solve(alternatives[0], AFTER_CAPTURE)
    chosen, plan = planner.solve_first(alternatives, AFTER_CAPTURE)
    assert chosen > 0 and all(a is b for a, b in zip(plan.waypoints, alternatives[chosen], strict=True))
    # What the plan reaches is the turned primitive: the tip at pick and place as it asks.
    for waypoint, path in zip(plan.waypoints, plan.paths):
        if waypoint.name in ("pick", "place"):
            np.testing.assert_allclose(MODEL.fk(path[-1], DEFAULT_T_FLANGE_TIP), waypoint.T_base_tip, atol=2e-3)
    # A primitive the planner can do unturned is done unturned.
    assert planner.solve_first(alternatives, HOME_JOINT_POSITIONS)[0] == 0


def test_when_no_alternative_can_be_done_the_first_ones_reason_is_given():
    planner = PrimitivePlanner(MODEL, DEFAULT_T_FLANGE_TIP)
    far = SEED13_PLACE.copy()
    far[:3, 3] = (0.9, 0.5, 0.1)
    alternatives = cup_turned_primitives(SEED13_PICK, far)
    with pytest.raises(PrimitivePlanningError, match=r"beyond reach.*\(and 11 alternatives refused too\)") as refused:
        planner.solve_first(alternatives, AFTER_CAPTURE)
    assert refused.value.waypoint == "transfer"
