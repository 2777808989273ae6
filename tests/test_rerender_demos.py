"""rerender_demos: an episode's views rendered again from a real NeRF fit to the capture set it keeps."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "mira_perception" / "test"))

import nerf_sim_scene

from mira_common.camera import CameraIntrinsics
from mira_common.views import orthographic_view
from mira_policy.episodes import StoredEpisode, ViewLabel, load_episode, write_episode
from mira_policy.rerender import main

FIT_ITERATIONS = 60


@pytest.fixture(scope="module")
def scene_and_views():
    cid = nerf_sim_scene.build_scene()
    try:
        capture = nerf_sim_scene.capture(cid, nerf_sim_scene.ring_poses(30), CameraIntrinsics().scaled(0.25))
        # Around the ring centre, top-down and tilted, 0.5 m from the table.
        views = [
            orthographic_view(r, q, width=40, height=20, pixel_size_m=0.005, standoff_m=0.5, center_base=(0.5, 0, 0))
            for r, q in ((0.0, 0.0), (0.3, -0.2))
        ]
        _, truth_depth, _ = nerf_sim_scene.render_views(cid, views)
    finally:
        p.disconnect(cid)
    return capture, views, truth_depth


def _badly_rendered_episode(seed: int, capture, views) -> StoredEpisode:
    """What a far too short fit leaves: black images and no depth anywhere."""
    return StoredEpisode(
        task="block-insertion",
        distribution="in-distribution",
        seed=seed,
        views=views,
        roles=["pick", "place"],
        rgb=np.zeros((2, 20, 40, 3), np.uint8),
        depth_m=np.full((2, 20, 40), np.nan, np.float32),
        pick=ViewLabel(0, 20.0, 10.0, 0.5),
        place=ViewLabel(1, 12.0, 8.0, 0.48, 0.7),
        oracle={"T_base_tip_pick": np.eye(4).tolist(), "T_base_tip_place": np.eye(4).tolist(), "object_name": "block"},
        labels_extra={"theta_pick_rad": 0.1},
        info={"fit_iterations": 3},
        capture=capture,
    )


def test_rerender_replaces_the_renders_and_keeps_everything_else(tmp_path, scene_and_views, capsys):
    capture, views, truth_depth = scene_and_views
    data, out = tmp_path / "data", tmp_path / "out"
    original = _badly_rendered_episode(2, capture, views)
    write_episode(data, original)
    no_capture = _badly_rendered_episode(4, capture, views)
    no_capture.capture = None
    write_episode(data, no_capture)

    assert main(["--data", str(data), "--out", str(out), "--fit-iterations", str(FIT_ITERATIONS)]) == 1
    log = capsys.readouterr().out
    assert "seed_000004: not rendered - episode of seed 4 keeps no capture set" in log
    assert "[1/2] seed_000002: 60 iterations (before 3)" in log

    new = load_episode(out / "seed_000002", with_capture=True)
    assert (new.pick, new.place, new.roles) == (original.pick, original.place, original.roles)
    assert new.oracle == original.oracle and new.labels_extra == original.labels_extra
    assert all(np.allclose(a.T_base_view, b.T_base_view) for a, b in zip(new.views, views))
    assert all(np.array_equal(a, b) for a, b in zip(new.capture.images, capture.images))
    assert new.info["fit_iterations"] == FIT_ITERATIONS and new.info["rendered_before"] == {"fit_iterations": 3}
    # The new renders are the fitted scene: depth where there was none, close to pybullet's truth.
    assert np.isfinite(new.depth_m).mean() > 0.9 and new.rgb.mean() > 30
    error_mm = 1e3 * np.nanmedian(np.abs(new.depth_m - truth_depth))
    print(f"rerendered depth: median error {error_mm:.1f} mm after {FIT_ITERATIONS} iterations")
    assert error_mm < 10.0  # 3.4 mm measured (20 iterations: 9.9)
    assert np.isfinite(new.info["label_depth_error_mm"]["pick"])

    # A second run resumes: the finished episode is left as it is.
    stamp = (out / "seed_000002" / "episode.json").stat().st_mtime_ns
    assert main(["--data", str(data), "--out", str(out), "--fit-iterations", str(FIT_ITERATIONS)]) == 1
    assert "1 episodes already in" in capsys.readouterr().out
    assert (out / "seed_000002" / "episode.json").stat().st_mtime_ns == stamp


@pytest.mark.parametrize(
    "extra, message",
    [([], "give a fit budget"), (["--fit-iterations", "5", "--same"], "--out must differ from --data")],
)
def test_rerender_refuses_bad_arguments(tmp_path, capsys, extra, message):
    data = tmp_path / "data"
    out = data if "--same" in extra else tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        main(["--data", str(data), "--out", str(out), *[a for a in extra if a != "--same"]])
    assert exc.value.code == 2 and message in capsys.readouterr().err
