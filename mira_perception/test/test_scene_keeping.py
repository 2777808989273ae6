"""Which fitted scenes the NeRF node keeps: the newest few, and any pinned for teaching."""

from __future__ import annotations

from mira_perception.nerf_node import scenes_to_drop


def test_the_oldest_unpinned_scenes_go_and_pinned_ones_stay():
    scenes = ["scene-0001", "scene-0002", "scene-0003", "scene-0004", "scene-0005"]
    assert scenes_to_drop(scenes, set(), 3) == ["scene-0001", "scene-0002"]
    assert scenes_to_drop(scenes, {"scene-0001"}, 3) == ["scene-0002"]
    assert scenes_to_drop(scenes, {"scene-0001", "scene-0002"}, 3) == []
    assert scenes_to_drop(scenes[:2], set(), 3) == []
