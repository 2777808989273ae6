"""Episode format: round trip, atomic writes, resume bookkeeping (tiny fake episodes, no ROS)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import mira_policy.episodes as episodes
from mira_common.camera import CameraIntrinsics
from mira_common.capture_set import CaptureSet
from mira_common.views import orthographic_view, perspective_view
from mira_policy.agent import rotation_bin
from mira_policy.episodes import (
    EpisodeDirectory,
    StoredEpisode,
    ViewLabel,
    complete_seeds,
    episode_name,
    is_complete,
    load_episode,
    record_skipped,
    remove_stale_temporaries,
    seeds_of_other_splits,
    seeds_to_collect,
    write_episode,
)


def tiny_capture(rng: np.random.Generator) -> CaptureSet:
    k = CameraIntrinsics(width=32, height=24, fx=20.0, fy=20.0, cx=16.0, cy=12.0)
    return CaptureSet(
        images=[rng.integers(0, 256, (24, 32, 3), dtype=np.uint8) for _ in range(2)],
        T_base_camera=np.stack([np.eye(4), np.eye(4)]),
        intrinsics=k,
        joint_positions=rng.standard_normal((2, 6)),
        stamps_s=np.array([1.0, 2.0]),
    )


def tiny_episode(seed: int, with_capture: bool = True) -> StoredEpisode:
    rng = np.random.default_rng(seed)
    views = [
        orthographic_view(r, p, width=32, height=16, pixel_size_m=0.03) for r, p in ((0, 0), (0.3, -0.2), (-0.5, 0.4))
    ]
    depth = rng.uniform(0.4, 0.6, (3, 16, 32)).astype(np.float32)
    depth[2, 0, :5] = np.nan
    return StoredEpisode(
        task="block-insertion",
        distribution="in-distribution",
        seed=seed,
        views=views,
        roles=["pick", "place", "negative"],
        rgb=rng.integers(0, 256, (3, 16, 32, 3), dtype=np.uint8),
        depth_m=depth,
        pick=ViewLabel(0, 10.4, 5.6, 0.5),
        place=ViewLabel(1, 20.0, 3.2, 0.45, 1.3),
        oracle={"T_base_tip_pick": np.eye(4).tolist(), "T_base_tip_place": np.eye(4).tolist(), "object_name": "block"},
        labels_extra={"theta_pick_rad": 0.25},
        info={"fit_psnr_db": 21.5},
        capture=tiny_capture(rng) if with_capture else None,
    )


def test_round_trip_keeps_views_labels_capture_and_gives_demonstrations(tmp_path):
    original = tiny_episode(4)
    path = write_episode(tmp_path, original)
    assert path.name == episode_name(4) == "seed_000004"
    loaded = load_episode(path, with_capture=True)
    assert np.array_equal(loaded.rgb, original.rgb)
    assert np.array_equal(loaded.depth_m, original.depth_m, equal_nan=True)
    for a, b in zip(loaded.views, original.views):
        assert np.allclose(a.T_base_view, b.T_base_view) and (a.width, a.height, a.pixel_size_m) == (32, 16, 0.03)
        assert (a.roll_rad, a.pitch_rad) == (b.roll_rad, b.pitch_rad)
    assert loaded.roles == ["pick", "place", "negative"]
    assert (loaded.pick, loaded.place) == (original.pick, original.place)
    assert loaded.labels_extra == {"theta_pick_rad": 0.25} and loaded.info == {"fit_psnr_db": 21.5}
    assert [np.array_equal(a, b) for a, b in zip(loaded.capture.images, original.capture.images)] == [True, True]
    source = EpisodeDirectory(tmp_path, n_rotations=36)
    assert len(source) == 1 and source.seeds() == [4]
    demo = source[0]
    assert (demo.pick.view_index, demo.pick.u, demo.pick.v) == (0, 10, 6)
    assert (demo.place.view_index, demo.place.u, demo.place.v) == (1, 20, 3)
    assert demo.place.rotation_bin == rotation_bin(1.3, 36) == 7
    assert demo.rgb.dtype == np.float32 and demo.rgb.max() <= 1.0


def test_perspective_views_of_the_ablation_round_trip(tmp_path):
    original = tiny_episode(6)
    original.views = [perspective_view(r, p, width=32, height=16, pixel_size_m=0.03) for r, p in ((0, 0), (0.3, -0.2))]
    original.views.append(orthographic_view(0.1, 0.1, width=32, height=16, pixel_size_m=0.03))
    loaded = load_episode(write_episode(tmp_path, original))
    assert [v.projection for v in loaded.views] == ["perspective", "perspective", "orthographic"]
    for a, b in zip(loaded.views, original.views):
        assert type(a) is type(b) and np.allclose(a.T_base_view, b.T_base_view) and a.fx == pytest.approx(b.fx)
    point = np.array([0.55, -0.1, 0.03])
    assert loaded.views[1].point_to_pixel(point) == pytest.approx(original.views[1].point_to_pixel(point))


def test_existing_episode_is_not_overwritten(tmp_path):
    write_episode(tmp_path, tiny_episode(2))
    with pytest.raises(FileExistsError):
        write_episode(tmp_path, tiny_episode(2))


def test_a_failed_write_leaves_no_episode_and_no_temporary(tmp_path, monkeypatch):
    calls = []

    def fail_on_second(path, array):
        calls.append(path)
        if len(calls) == 2:
            raise OSError("disk full")
        np.lib.format.write_array(open(path, "wb"), array)

    monkeypatch.setattr(episodes.np, "save", fail_on_second)
    with pytest.raises(OSError, match="disk full"):
        write_episode(tmp_path, tiny_episode(6, with_capture=False))
    monkeypatch.undo()
    assert not is_complete(tmp_path, 6)
    assert list(tmp_path.iterdir()) == []


def test_a_killed_writer_leaves_only_a_hidden_temporary_that_is_ignored_and_cleaned(tmp_path):
    write_episode(tmp_path, tiny_episode(0))
    stale = tmp_path / ".seed_000002.tmp-abc123"
    (stale / "views").mkdir(parents=True)
    (stale / "views" / "view_000.png").write_bytes(b"partial")
    assert len(EpisodeDirectory(tmp_path, 36)) == 1 and complete_seeds(tmp_path) == [0]
    assert remove_stale_temporaries(tmp_path) == [stale]
    assert not stale.exists() and is_complete(tmp_path, 0)


def test_seeds_to_collect_resumes_past_complete_and_skipped_seeds(tmp_path):
    write_episode(tmp_path, tiny_episode(0, with_capture=False))
    write_episode(tmp_path, tiny_episode(4, with_capture=False))
    record_skipped(tmp_path, 2, "labels outside the views")
    wanted = seeds_to_collect(tmp_path, 4)
    first = next(wanted)
    assert first == 6  # 0 and 4 are done, 2 is unusable; only even (training) seeds
    write_episode(tmp_path, tiny_episode(first, with_capture=False))
    assert next(wanted) == 8
    write_episode(tmp_path, tiny_episode(8, with_capture=False))
    assert list(wanted) == []  # four complete: nothing more
    assert complete_seeds(tmp_path) == [0, 4, 6, 8]
    assert EpisodeDirectory(tmp_path, 36, limit=2).seeds() == [0, 4]


def test_validation_episodes_come_from_their_own_seeds_and_never_share_a_directory_with_training(tmp_path):
    val, train = tmp_path / "val", tmp_path / "train"
    wanted = seeds_to_collect(val, 2, "validation")
    first = next(wanted)
    assert first == 1001  # odd, beyond every test seed
    write_episode(val, tiny_episode(first, with_capture=False))
    assert next(wanted) == 1003
    write_episode(train, tiny_episode(0, with_capture=False))
    assert seeds_of_other_splits(train, "train") == [] and seeds_of_other_splits(val, "train") == [1001]
    with pytest.raises(ValueError, match="not train seeds"):
        next(seeds_to_collect(val, 5, "train"))


def test_collect_demos_refuses_a_directory_of_another_split_before_starting_its_node(tmp_path, capsys):
    from mira_policy.collect import main

    write_episode(tmp_path, tiny_episode(1001, with_capture=False))
    assert main(["collect_demos", "--episodes", "2", "--out", str(tmp_path)]) == 2
    assert "1001" in capsys.readouterr().err and complete_seeds(tmp_path) == [1001]


def taught(episode: StoredEpisode) -> StoredEpisode:
    """``episode`` as a person taught it: no seed, distribution or oracle."""
    episode.seed, episode.distribution, episode.oracle = None, None, None
    episode.taught = {"by": "ana", "at": "2027-01-05T10:15:02+00:00", "method": "clicked"}
    return episode


def test_a_taught_episode_has_no_seed_and_trains_beside_collected_ones(tmp_path):
    write_episode(tmp_path, tiny_episode(2))
    path = write_episode(tmp_path, taught(tiny_episode(5)))
    assert re.fullmatch(r"taught_\d{8}-\d{6}-[0-9a-f]{4}", path.name)
    loaded = load_episode(path, with_capture=True)
    assert loaded.seed is None and loaded.distribution is None and loaded.oracle is None
    assert loaded.taught == {"by": "ana", "at": "2027-01-05T10:15:02+00:00", "method": "clicked"}
    assert loaded.capture is not None and (loaded.pick, loaded.place) == (tiny_episode(5).pick, tiny_episode(5).place)
    source = EpisodeDirectory(tmp_path, n_rotations=36)
    assert source.names() == ["seed_000002", path.name] and source.seeds() == [2]
    assert len(source) == 2 and source[1].pick.u == 10
    # taught episodes count towards the episodes wanted, and are never a split of seeds
    assert complete_seeds(tmp_path) == [2] and seeds_of_other_splits(tmp_path, "train") == []
    assert list(seeds_to_collect(tmp_path, 2)) == []
    assert len(EpisodeDirectory(tmp_path, 36, distribution="in-distribution")) == 1


def test_two_episodes_taught_in_one_second_get_two_directories(tmp_path):
    names = {write_episode(tmp_path, taught(tiny_episode(5, with_capture=False))).name for _ in range(3)}
    assert len(names) == 3


def test_an_episode_is_either_the_oracles_or_taught(tmp_path):
    with pytest.raises(ValueError, match="exactly one of oracle and taught"):
        StoredEpisode(**{**tiny_episode(3).__dict__, "taught": {"by": "x", "at": "", "method": "clicked"}})
    bad = taught(tiny_episode(3))
    with pytest.raises(ValueError, match=r"taught\.method"):
        StoredEpisode(**{**bad.__dict__, "taught": {"by": "x", "method": "guessed"}})


def test_episodes_of_the_first_format_still_load(tmp_path):
    path = write_episode(tmp_path, tiny_episode(4))
    meta = json.loads((path / "episode.json").read_text())
    meta["format_version"] = 1
    del meta["taught"]
    (path / "episode.json").write_text(json.dumps(meta))
    loaded = load_episode(path)
    assert loaded.seed == 4 and loaded.taught is None and loaded.oracle["object_name"] == "block"
    meta["format_version"] = 7
    (path / "episode.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="unsupported episode format 7"):
        load_episode(path)


def test_an_episode_written_again_keeps_its_name(tmp_path):
    source = write_episode(tmp_path / "a", taught(tiny_episode(5, with_capture=False)))
    again = write_episode(tmp_path / "b", load_episode(source), name=source.name)  # as rerender_demos does
    assert again.name == source.name
    with pytest.raises(ValueError, match="not an episode name"):
        write_episode(tmp_path / "b", tiny_episode(2), name="../elsewhere")
