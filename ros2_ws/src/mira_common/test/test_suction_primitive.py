"""The suction primitive's waypoints: order, geometry and suction switching; its cup-turned
alternatives move the part alike."""

from __future__ import annotations

import numpy as np
import pytest

from mira_common.frames import carried_pose, make_transform, rotation_angle, rotation_from_rpy
from mira_common.suction_primitive import (
    CUP_TURNS_RAD,
    SuctionPrimitiveConfig,
    cup_turn_deg,
    cup_turn_rad,
    cup_turned_primitives,
    plan_suction_primitive,
)


def _poses():
    T_pick = make_transform(rotation_from_rpy(np.pi + 0.4, 0.2, 0.3), (0.5, 0.1, 0.05))
    T_place = make_transform(rotation_from_rpy(np.pi - 0.3, -0.5, 1.0), (0.45, -0.2, 0.08))
    return T_pick, T_place


def test_waypoints_follow_the_primitive():
    T_pick, T_place = _poses()
    config = SuctionPrimitiveConfig()
    waypoints = plan_suction_primitive(T_pick, T_place, config)
    names = [w.name for w in waypoints]
    assert names == ["pre_pick", "pick", "lift", "transfer", "pre_place", "place", "retreat"]
    by_name = {w.name: w for w in waypoints}
    z_pick, z_place = T_pick[:3, 2], T_place[:3, 2]
    # Pre-pick is back along the tip z axis (away from the surface), same orientation.
    assert np.allclose(by_name["pre_pick"].T_base_tip[:3, 3], T_pick[:3, 3] - 0.10 * z_pick)
    assert np.allclose(by_name["pre_pick"].T_base_tip[:3, :3], T_pick[:3, :3])
    # The descent may overtravel into the part and stops on contact; suction turns on there.
    pick = by_name["pick"]
    assert pick.until_contact and pick.suction is True and pick.linear
    assert np.allclose(pick.T_base_tip[:3, 3], T_pick[:3, 3] + config.contact_overtravel_m * z_pick)
    # Lift is straight up in base z.
    assert np.allclose(by_name["lift"].T_base_tip[:3, 3], T_pick[:3, 3] + [0.0, 0.0, 0.15])
    assert by_name["transfer"].T_base_tip[2, 3] >= by_name["pre_place"].T_base_tip[2, 3]
    assert np.allclose(by_name["transfer"].T_base_tip[:2, 3], by_name["pre_place"].T_base_tip[:2, 3])
    assert np.allclose(by_name["pre_place"].T_base_tip[:3, 3], T_place[:3, 3] - 0.10 * z_place)
    place = by_name["place"]
    assert place.suction is False and not place.until_contact
    assert np.allclose(place.T_base_tip[:3, 3], T_place[:3, 3] - config.place_offset_m * z_place)
    assert np.allclose(by_name["retreat"].T_base_tip[:3, 3], T_place[:3, 3] - 0.10 * z_place)
    assert [w.suction for w in waypoints].count(None) == 5


def test_transfer_is_high_enough_when_the_place_is_above_the_lift():
    T_pick, T_place = _poses()
    T_place[2, 3] = 0.5
    by_name = {w.name: w for w in plan_suction_primitive(T_pick, T_place)}
    assert np.allclose(by_name["transfer"].T_base_tip, by_name["pre_place"].T_base_tip)


def test_invalid_inputs_raise():
    T_pick, _ = _poses()
    with pytest.raises(ValueError, match="T_base_tip_place"):
        plan_suction_primitive(T_pick, np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="approach_distance_m"):
        SuctionPrimitiveConfig(approach_distance_m=-0.1)


def test_cup_turned_alternatives_move_the_part_alike():
    T_pick, T_place = _poses()
    T_base_part = make_transform(rotation_from_rpy(0.3, -0.2, 0.7), (0.52, 0.11, 0.02))
    alternatives = cup_turned_primitives(T_pick, T_place)
    assert len(alternatives) == 1 + len(CUP_TURNS_RAD)
    unturned = plan_suction_primitive(T_pick, T_place)
    assert all(np.allclose(a.T_base_tip, b.T_base_tip) for a, b in zip(alternatives[0], unturned))
    unturned_by_name = {w.name: w.T_base_tip for w in unturned}
    expected = carried_pose(unturned_by_name["pick"], unturned_by_name["place"], T_base_part)
    for angle, waypoints in zip(CUP_TURNS_RAD, alternatives[1:]):
        by_name = {w.name: w.T_base_tip for w in waypoints}
        # Same tip positions and cup axes (so the same safety checks hold), the wrist turned ...
        for w, u in zip(waypoints, unturned):
            assert np.allclose(w.T_base_tip[:3, 3], u.T_base_tip[:3, 3]) and np.allclose(
                w.T_base_tip[:3, 2], u.T_base_tip[:3, 2]
            )
        assert np.isclose(rotation_angle(unturned[1].T_base_tip[:3, :3].T @ by_name["pick"][:3, :3]), abs(angle))
        # ... and the part carried to the same pose.
        np.testing.assert_allclose(carried_pose(by_name["pick"], by_name["place"], T_base_part), expected, atol=1e-9)


def test_cup_turn_of_an_alternative():
    assert cup_turn_rad(0) == 0.0 and cup_turn_rad(1) == CUP_TURNS_RAD[0]
    with pytest.raises(ValueError):
        cup_turn_rad(-1)  # "none ran" is not a turn
    assert cup_turn_deg(0) == 0 and cup_turn_deg(2) == -30 and cup_turn_deg(-1) is None
