"""A fitted scene written to disk and read back renders what the fit in memory rendered."""

import nerf_sim_scene
import numpy as np
import pytest
import torch

from mira_common.camera import CameraIntrinsics
from mira_common.views import orthographic_view
from mira_perception.nerf import FitConfig, fit_scene
from mira_perception.nerf.scene_file import load_scene, save_scene

SMALL = CameraIntrinsics().scaled(0.25)  # 160 x 120


@pytest.fixture(scope="module")
def fitted():
    cid = nerf_sim_scene.build_scene()
    train = nerf_sim_scene.capture(cid, nerf_sim_scene.ring_poses(30), SMALL)
    # 20 iterations pass both upsamplings (4 mm voxels) and one occupancy update (at 16).
    scene, stats = fit_scene(train, FitConfig(max_iterations=20, image_scale=0.5, device="cpu"))
    assert scene.field.voxel_size_m == pytest.approx(0.004) and scene.occupancy.fraction < 1.0
    return scene, stats, train


def test_a_reloaded_scene_renders_the_same_images(fitted, tmp_path):
    scene, stats, train = fitted
    path = save_scene(scene, tmp_path / "fits" / "seed-1.scene", {"fit_id": "abc", "iterations": stats.iterations})
    assert [p.name for p in path.parent.iterdir()] == ["seed-1.scene"]  # no temporary left behind
    saved = load_scene(path, "cpu")
    assert saved.info == {"fit_id": "abc", "iterations": stats.iterations}
    again = saved.scene
    assert again.field.voxel_size_m == scene.field.voxel_size_m
    assert again.field.density_scale == scene.field.density_scale
    assert torch.equal(again.occupancy.occupied, scene.occupancy.occupied)
    assert again.occupancy.bounds == scene.occupancy.bounds
    views = [orthographic_view(r, p, width=48, height=32, pixel_size_m=0.008) for r, p in ((0, 0), (0.4, -0.3))]
    a, b = scene.render_orthographic(views), again.render_orthographic(views)
    assert a.mask.any()
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth_m, b.depth_m, equal_nan=True)
    a = scene.render_perspective(train.T_base_camera[:2], SMALL.scaled(0.25))
    b = again.render_perspective(train.T_base_camera[:2], SMALL.scaled(0.25))
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth_m, b.depth_m, equal_nan=True)


def test_files_that_are_not_scenes_are_refused(fitted, tmp_path):
    with pytest.raises(ValueError, match="no scene file"):
        load_scene(tmp_path / "missing.scene")
    junk = tmp_path / "junk.scene"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="not a readable scene file"):
        load_scene(junk)
    other = tmp_path / "weights.pt"
    torch.save({"model": {}}, other)
    with pytest.raises(ValueError, match="is not a mira-scene"):
        load_scene(other)
    # A truncated file (a copy cut short) is refused too, not half-loaded.
    whole = save_scene(fitted[0], tmp_path / "whole.scene")
    cut = tmp_path / "cut.scene"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    with pytest.raises(ValueError, match="not a readable scene file"):
        load_scene(cut)
