"""The Teach panel's pure parts: the dataset's episodes as read from disk, the poses drawn on a view."""

from __future__ import annotations

import json

import numpy as np

from mira_common.frames import make_transform
from mira_common.views import R_BASE_TOPDOWN, orthographic_view
from mira_console.teach_panel import MARK_COLOURS, ChosenPose, dataset_episodes, draw_marks, taught_method


def write_meta(directory, meta: dict) -> None:
    directory.mkdir(parents=True)
    (directory / "episode.json").write_text(json.dumps(meta))


def test_the_dataset_lists_complete_episodes_and_who_taught_them(tmp_path):
    write_meta(tmp_path / "seed_000002", {"task": "block-insertion", "oracle": {"object_name": "block"}})
    taught = {"by": "ana", "at": "2027-01-05T10:15:02+00:00", "method": "clicked"}
    write_meta(tmp_path / "taught_20270105-101502-3f2a", {"task": "block-insertion", "oracle": None, "taught": taught})
    (tmp_path / ".taught_20270105-101503-0000.tmp-x").mkdir()  # being written
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "episode.json").write_text("{not json")
    listed = dataset_episodes(tmp_path)
    assert [e["name"] for e in listed] == ["seed_000002", "taught_20270105-101502-3f2a"]
    assert listed[0]["by"] == "sim oracle" and listed[0]["method"] == "oracle"
    assert listed[1] == {"name": "taught_20270105-101502-3f2a", "task": "block-insertion", **taught}
    assert dataset_episodes(tmp_path / "missing") == []


def test_a_chosen_pose_is_drawn_where_it_projects():
    view = orthographic_view(0.0, 0.0)
    T = make_transform(R_BASE_TOPDOWN, np.array([0.52, 0.03, 0.02]))
    u, v, _ = view.point_to_pixel(T[:3, 3])
    pose = ChosenPose("place", T, "", view_deg=(0.0, 0.0), pixel=(u, v))
    rgb = np.zeros((view.height, view.width, 3), np.uint8)
    drawn = draw_marks(rgb, view, [pose])
    assert rgb.max() == 0  # the render itself is kept as it was
    ring = drawn[round(v) - 8 : round(v) + 9, round(u) - 8 : round(u) + 9]
    assert (ring == MARK_COLOURS["place"]).all(axis=-1).sum() > 20
    assert pose.summary()["xyz_mm"] == [520.0, 30.0, 20.0]


def test_the_episode_says_how_its_poses_were_shown():
    T = np.eye(4)
    clicked, freedrive = ChosenPose("pick", T, ""), ChosenPose("place", T, "", source="freedrive")
    assert taught_method([clicked, clicked]) == "clicked"
    assert taught_method([freedrive, freedrive]) == "freedrive"
    assert taught_method([clicked, freedrive]) == "clicked and freedrive"
