"""Label geometry: aligned views, the pick-frame place, seeds split."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mira_common.frames import make_transform, rotation_from_rpy, rotation_z
from mira_common.views import R_BASE_TOPDOWN, tilted_view_rotation
from mira_policy.agent import pixel_to_pose, pose_to_pixel
from mira_policy.augment import offset_place_pixel
from mira_policy.labels import aligned_view, demonstration_labels, roll_pitch_of_direction
from mira_policy.seeds import TEST_SEEDS, check_seed, evaluation_seed, seed_split, training_seed, validation_seed


def tip_pose(roll: float, pitch: float, yaw: float, position) -> np.ndarray:
    """A suction tip pose, z into a surface tilted by (roll, pitch), turned by yaw about it."""
    return make_transform(rotation_from_rpy(roll, pitch, 0.0) @ R_BASE_TOPDOWN @ rotation_z(yaw), np.array(position))


@pytest.mark.parametrize("roll,pitch", [(0.0, 0.0), (0.4, -0.3), (-0.7, 0.6), (0.2, 0.75)])
def test_roll_pitch_of_direction_inverts_the_grid_rotation(roll, pitch):
    d = tilted_view_rotation(roll, pitch)[:, 2]
    assert np.allclose(roll_pitch_of_direction(d), (roll, pitch), atol=1e-12)


def test_aligned_view_puts_the_tip_at_its_projected_pixel_with_zero_pick_angle():
    T_pick = tip_pose(0.35, -0.2, 1.1, (0.55, -0.12, 0.06))
    T_place = tip_pose(-0.25, 0.3, -2.0, (0.42, 0.2, 0.08))
    labels = demonstration_labels(T_pick, T_place)
    view = labels.pick_view
    assert np.allclose(view.direction, T_pick[:3, 2], atol=1e-12)  # rays along the tip's z
    u, v, depth = view.point_to_pixel(T_pick[:3, 3])
    assert (labels.pick.u, labels.pick.v, labels.pick.depth_m) == pytest.approx((u, v, depth))
    assert np.allclose(view.pixel_to_point(labels.pick.u, labels.pick.v, labels.pick.depth_m), T_pick[:3, 3])
    # The agent's pick (angle 0 at the label pixel) is the oracle's pick turned about its own axis.
    T_agent = pixel_to_pose(view, labels.pick.u, labels.pick.v, labels.pick.depth_m, 0.0)
    assert np.allclose(T_agent, labels.T_base_tip_pick, atol=1e-9)
    assert np.allclose(T_agent[:3, 2], T_pick[:3, 2]) and np.allclose(T_agent[:3, 3], T_pick[:3, 3])
    assert labels.theta_pick_rad == pytest.approx(pose_to_pixel(view, T_pick)[3])


def test_place_for_the_agents_grasp_puts_the_part_where_the_oracle_would():
    T_object = make_transform(rotation_from_rpy(0.3, -0.1, 0.7), np.array([0.5, 0.1, 0.05]))
    T_goal = make_transform(rotation_from_rpy(-0.2, 0.25, -1.4), np.array([0.45, -0.2, 0.07]))
    T_pick = tip_pose(0.3, -0.1, 0.9, T_object[:3, 3])
    T_place = T_goal @ np.linalg.inv(np.linalg.inv(T_pick) @ T_object)  # oracle: same grasp at the goal
    labels = demonstration_labels(T_pick, T_place)
    grasp = np.linalg.inv(labels.T_base_tip_pick) @ T_object  # the part in the agent's tip frame
    assert np.allclose(labels.T_base_tip_place @ grasp, T_goal, atol=1e-9)
    # The place label reproduces that pose through the agent's own pixel -> pose conversion.
    p = labels.place
    T = pixel_to_pose(labels.place_view, p.u, p.v, p.depth_m, p.angle_rad)
    assert np.allclose(T, labels.T_base_tip_place, atol=1e-9)
    assert labels.in_view()
    assert 0 <= labels.place_rotation_bin(36) < 36
    assert labels.place_rotation_bin(36) == round(p.angle_rad / (2 * math.pi / 36)) % 36


def test_a_view_for_an_upward_direction_is_refused():
    with pytest.raises(ValueError, match="down"):
        aligned_view(make_transform(np.eye(3), np.zeros(3)))  # tip z = +z: pointing up


def test_training_and_evaluation_seeds_never_overlap():
    train = {training_seed(i) for i in range(100)}
    test = {evaluation_seed(i) for i in range(100)}
    assert not train & test and all(seed_split(s) == "train" for s in train)
    check_seed(4, "train")
    with pytest.raises(ValueError, match="test seed"):
        check_seed(3, "train")


def test_validation_seeds_are_neither_training_nor_test_seeds():
    validation = {validation_seed(i) for i in range(100)}
    test = {evaluation_seed(i) for i in range(TEST_SEEDS)}
    assert not validation & test and not validation & {training_seed(i) for i in range(1000)}
    assert all(seed_split(s) == "validation" for s in validation) and all(seed_split(s) == "test" for s in test)
    with pytest.raises(ValueError, match="test seeds"):
        evaluation_seed(TEST_SEEDS)  # would be the first validation seed
    with pytest.raises(ValueError, match="validation seed"):
        check_seed(validation_seed(0), "test")


@pytest.mark.parametrize("du,dv", [(9.0, 0.0), (0.0, -7.0), (6.0, 5.0)])
def test_pick_offset_moves_the_place_as_the_part_held_off_centre_would(du, dv):
    # The part is rigid in the cup: the agent's tip moved by (du, dv) pixels in the pick view is
    # the same tip offset at the place, wherever the part's tilt and turn take it.
    T_pick = tip_pose(0.3, -0.1, 0.9, (0.5, 0.1, 0.05))
    T_place = tip_pose(-0.2, 0.25, -1.4, (0.45, -0.2, 0.07))
    labels = demonstration_labels(T_pick, T_place)
    px = labels.pick_view.pixel_size_m
    shift = make_transform(np.eye(3), np.array([du * px, dv * px, 0.0]))  # in the tip's own frame
    moved_pick = labels.pick_view.point_to_pixel((labels.T_base_tip_pick @ shift)[:3, 3])
    assert moved_pick[:2] == pytest.approx((labels.pick.u + du, labels.pick.v + dv), abs=1e-9)
    moved_place = labels.place_view.point_to_pixel((labels.T_base_tip_place @ shift)[:3, 3])
    expected = offset_place_pixel((labels.place.u, labels.place.v), (du, dv), labels.place.angle_rad)
    assert moved_place[:2] == pytest.approx(expected, abs=1e-9)
    assert abs(labels.place.angle_rad) > 0.3  # a turn the sign of which matters


def test_perspective_labels_reproduce_the_tip_poses_through_the_agents_conversion():
    # The perspective-view ablation: same labels, pinhole views at the aligned poses.
    T_pick = tip_pose(0.3, -0.1, 0.9, (0.5, 0.1, 0.05))
    T_place = tip_pose(-0.2, 0.25, -1.4, (0.45, -0.2, 0.07))
    labels = demonstration_labels(T_pick, T_place, projection="perspective")
    assert labels.pick_view.projection == labels.place_view.projection == "perspective"
    assert np.allclose(labels.pick_view.direction, T_pick[:3, 2], atol=1e-12)
    p, q = labels.pick, labels.place
    assert np.allclose(pixel_to_pose(labels.pick_view, p.u, p.v, p.depth_m, 0.0), labels.T_base_tip_pick, atol=1e-9)
    T = pixel_to_pose(labels.place_view, q.u, q.v, q.depth_m, q.angle_rad)
    assert np.allclose(T, labels.T_base_tip_place, atol=1e-9)
    ortho = demonstration_labels(T_pick, T_place)
    assert (p.u, p.v) != pytest.approx((ortho.pick.u, ortho.pick.v))  # a different image of the same pose
