"""What a demonstration renders and stores, from its tip poses (no ROS, no NeRF: synthetic renders)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mira_common.frames import make_transform, rotation_from_rpy
from mira_common.views import R_BASE_TOPDOWN, orthographic_view, view_grid
from mira_policy.inference import tip_pose_at_pixel
from mira_policy.labels import aligned_view
from mira_policy.recording import LabelsOutsideViews, demonstration_episode, demonstration_views


def tip(x: float, y: float, z: float, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    return make_transform(rotation_from_rpy(roll, pitch, yaw) @ R_BASE_TOPDOWN, np.array([x, y, z]))


def test_the_views_are_the_aligned_pair_and_distinct_grid_negatives_drawn_from_the_generator():
    T_pick, T_place = tip(0.45, 0.1, 0.04, 0.2, -0.1, 0.5), tip(0.6, -0.12, 0.02, -0.1, 0.15, 1.1)
    planned = demonstration_views(T_pick, T_place, np.random.default_rng(7), n_negatives=20)
    assert planned.roles == ["pick", "place"] + ["negative"] * 20
    assert np.allclose(planned.views[0].T_base_view, aligned_view(T_pick).T_base_view)
    grid = {(round(v.roll_rad, 9), round(v.pitch_rad, 9)) for v in view_grid()}
    negatives = {(round(v.roll_rad, 9), round(v.pitch_rad, 9)) for v in planned.views[2:]}
    assert len(negatives) == 20 and negatives <= grid
    again = demonstration_views(T_pick, T_place, np.random.default_rng(7), n_negatives=20)
    assert [v.roll_rad for v in again.views] == [v.roll_rad for v in planned.views]
    every = demonstration_views(T_pick, T_place, np.random.default_rng(7), n_negatives=500)
    assert len(every.views) == 2 + 121


def test_poses_outside_their_views_make_no_demonstration():
    with pytest.raises(LabelsOutsideViews, match="outside the aligned views"):
        demonstration_views(tip(0.5, 0.0, 0.02), tip(2.5, 0.0, 0.02), np.random.default_rng(0), 4)


def test_the_episode_keeps_the_labels_and_the_depth_error_at_them():
    T_pick, T_place = tip(0.5, 0.05, 0.04), tip(0.55, -0.1, 0.02, yaw=0.7)
    planned = demonstration_views(T_pick, T_place, np.random.default_rng(1), n_negatives=2)
    depth = np.full((4, 160, 320), 0.5, np.float32)
    label_depth = planned.labels.pick.depth_m
    depth[0] = label_depth + 0.002  # the render 2 mm behind the demonstrated tip
    rgb = np.zeros((4, 160, 320, 3), np.uint8)
    taught = {"by": "ana", "at": "2027-01-05T10:15:02+00:00", "method": "clicked"}
    episode = demonstration_episode(
        "block-insertion", planned, rgb, depth, {"fit_iterations": 800}, None, taught=taught
    )
    assert episode.seed is None and episode.taught == taught and episode.info["fit_iterations"] == 800
    assert episode.info["label_depth_error_mm"]["pick"] == pytest.approx(2.0, abs=1e-3)
    assert (episode.pick.view_index, episode.place.view_index) == (0, 1)
    assert episode.place.angle_rad == pytest.approx(planned.labels.place.angle_rad)


def test_a_pixel_becomes_the_pose_at_the_rendered_surface_less_the_offset():
    view = orthographic_view(math.radians(9), math.radians(-18))
    depth = np.full((view.height, view.width), 0.48, np.float32)
    T, surface = tip_pose_at_pixel(view, depth, 100.3, 60.6, "pick", offset_m=0.004, angle_rad=0.5)
    assert surface == pytest.approx(0.48)
    assert np.allclose(T[:3, 3], view.pixel_to_point(100.3, 60.6, 0.476))
    assert np.allclose(T[:3, 2], view.direction)  # the tool along the view's rays
    depth[58:64, 98:104] = np.nan
    with pytest.raises(ValueError, match="no surface rendered at pixel"):
        tip_pose_at_pixel(view, depth, 100.3, 60.6, "pick", 0.0)
    with pytest.raises(ValueError, match="outside the 320x160 view"):
        tip_pose_at_pixel(view, depth, 320.0, 10.0, "pick", 0.0)
