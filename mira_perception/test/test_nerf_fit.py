"""Fitting on a small pybullet tabletop, and input validation."""

import threading
import time

import nerf_sim_scene
import numpy as np
import pytest
import torch

from mira_common.camera import CameraIntrinsics
from mira_common.capture_set import CaptureSet
from mira_common.views import orthographic_view
from mira_perception.nerf import FitConfig, fit_scene
from mira_perception.nerf.trainer import fit_stream
from mira_perception.nerf.view_stream import CaptureAbandoned, ViewStream

SMALL = CameraIntrinsics().scaled(0.25)  # 160 x 120
# Measured on this 2-core machine: 97 iterations reached 25.8 dB held-out, 65 reached 21.0;
# the unfitted field renders ~16 dB.
MIN_HELDOUT_PSNR_DB = 22.0


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    return float(-10 * np.log10(np.mean((a.astype(float) / 255 - b.astype(float) / 255) ** 2)))


@pytest.fixture(scope="module")
def small_scene():
    cid = nerf_sim_scene.build_scene()
    train = nerf_sim_scene.capture(cid, nerf_sim_scene.ring_poses(30), SMALL)
    held = nerf_sim_scene.capture(cid, nerf_sim_scene.ring_poses(3, phase=0.5), SMALL)
    return train, held


def test_small_fit_converges(small_scene):
    train, held = small_scene
    seen = []
    # An iteration budget (with a time cap) keeps the test meaningful when other jobs load the cores.
    cfg = FitConfig(max_iterations=100, time_budget_s=45.0, image_scale=1.0, progress_every=10)
    scene, stats = fit_scene(train, cfg, progress=lambda it, loss, psnr, t: seen.append((it, loss, psnr, t)))
    assert stats.iterations > 10 and stats.elapsed_s < 45.0 + 10.0
    assert seen and seen[-1][0] <= stats.iterations and all(np.isfinite(s[1]) for s in seen)
    r = scene.render_perspective(held.T_base_camera, held.intrinsics)
    psnr = np.mean([_psnr(a, b) for a, b in zip(r.rgb_uint8(), held.images)])
    print(f"held-out PSNR {psnr:.2f} dB after {stats.iterations} iterations, {stats.elapsed_s:.1f} s")
    assert psnr > MIN_HELDOUT_PSNR_DB
    # Empty space was pruned (measured 0.35 of the 0.32 m tall box, 0.51 of a 0.22 m one).
    assert 0.0 < stats.occupancy_fraction < 0.7
    # Top-down orthographic depth around the ring centre: mostly the table top (z = 0), 0.5 m away.
    view = orthographic_view(0.0, 0.0, width=20, height=10, pixel_size_m=0.01, standoff_m=0.5)
    depth = scene.render_orthographic([view]).depth_m
    assert abs(np.nanmedian(depth) - 0.5) < 0.02  # 12 mm measured after 78 iterations: coarse geometry only
    # Chunks marched on several threads give the same images as one after another.
    views = [orthographic_view(r, p, width=40, height=20, pixel_size_m=0.01) for r, p in ((0, 0), (0.3, -0.2))]
    assert scene.render_workers == FitConfig().render_workers
    scene.render_workers = 1
    one = scene.render_orthographic(views, chunk=300)
    scene.render_workers = 3
    many = scene.render_orthographic(views, chunk=300)  # 6 chunks
    assert np.array_equal(one.rgb, many.rgb) and np.array_equal(one.opacity, many.opacity)
    assert np.array_equal(one.depth_m, many.depth_m, equal_nan=True) and one.mask.any()


def test_iteration_budget_is_respected(small_scene):
    train, _ = small_scene
    _, stats = fit_scene(train, FitConfig(max_iterations=3, image_scale=1.0))
    assert stats.iterations == 3


def _good() -> CaptureSet:
    k = CameraIntrinsics(16, 12, 10.0, 10.0, 8.0, 6.0)
    return CaptureSet(
        images=[np.zeros((12, 16, 3), np.uint8)] * 2, T_base_camera=np.stack([np.eye(4)] * 2), intrinsics=k
    )


def test_empty_capture_set_is_rejected():
    cs = CaptureSet(images=[], T_base_camera=np.zeros((0, 4, 4)), intrinsics=CameraIntrinsics())
    with pytest.raises(ValueError, match="empty"):
        fit_scene(cs, FitConfig(max_iterations=1))


def test_nan_pose_is_rejected():
    cs = _good()
    cs.T_base_camera[1, 0, 3] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        fit_scene(cs, FitConfig(max_iterations=1))


def test_mismatched_intrinsics_are_rejected():
    cs = _good()
    cs.intrinsics = CameraIntrinsics(32, 24, 10.0, 10.0, 16.0, 12.0)
    with pytest.raises(ValueError, match="does not match intrinsics"):
        fit_scene(cs, FitConfig(max_iterations=1))


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="image_scale"):
        fit_scene(_good(), FitConfig(image_scale=0.0))
    with pytest.raises(ValueError, match="voxel_schedule"):
        fit_scene(_good(), FitConfig(voxel_schedule=((0.5, 0.01),)))
    with pytest.raises(ValueError, match="render_workers"):
        fit_scene(_good(), FitConfig(render_workers=0))


def test_a_fit_follows_its_seed_not_the_global_rng(small_scene):
    """Same seed, different global RNG state: the same field (nn.Linear alone would draw globally)."""
    train, _ = small_scene

    def fitted(global_seed: int, seed: int):
        torch.manual_seed(global_seed)
        scene, _ = fit_scene(train, FitConfig(max_iterations=2, image_scale=0.25, seed=seed, device="cpu"))
        return torch.cat([p.detach().flatten() for p in scene.field.parameters()])

    a, b = fitted(1, seed=0), fitted(2, seed=0)
    assert torch.equal(a, b)
    assert not torch.equal(a, fitted(1, seed=1))


def _stream_of(capture: CaptureSet, n: int) -> ViewStream:
    stream = ViewStream(len(capture))
    for i in range(n):
        stream.add(capture.images[i], capture.T_base_camera[i], capture.intrinsics, capture.joint_positions[i])
    return stream


def test_a_streamed_fit_starts_on_half_the_views_and_keeps_the_rest_of_its_budget_for_all(small_scene):
    """Not before half the capture has landed; then on the views landed so far, up to the streaming
    fraction until the last view lands, then the rest of its budget; the scene knows every view."""
    train, _ = small_scene
    stream = _stream_of(train, len(train) // 2 - 1)
    seen: list[int] = []
    cfg = FitConfig(max_iterations=40, image_scale=1.0, progress_every=1, streaming_budget_fraction=0.25)
    out: dict = {}
    fitter = threading.Thread(
        target=lambda: out.update(fit=fit_stream(stream, cfg, progress=lambda it, *_: seen.append(it)))
    )
    fitter.start()
    time.sleep(1.5)
    assert not seen, "started before half the views had landed"
    i = len(stream)
    stream.add(train.images[i], train.T_base_camera[i], train.intrinsics)
    deadline = time.monotonic() + 60.0
    while (not seen or seen[-1] < 10) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)  # time for iterations beyond the cap, if the fit ignored it
    assert seen and seen[-1] == 10 and fitter.is_alive()
    for i in range(len(stream), len(train)):  # the rest land: one more iteration each at most
        stream.add(train.images[i], train.T_base_camera[i], train.intrinsics)
    stream.finish()
    fitter.join(60.0)
    _, stats = out["fit"]
    assert stats.iterations == 40 and seen[-1] == 40
    assert 1.0 < stats.while_capturing_s < stats.elapsed_s - 1.5  # not the wait for the first half
    assert len(stream.capture_set()) == len(train)


def test_a_streamed_fit_of_a_whole_capture_is_the_fit_of_the_capture(small_scene):
    train, _ = small_scene
    cfg = FitConfig(max_iterations=3, image_scale=0.25, device="cpu")
    a, stats = fit_scene(train, cfg)
    b, _ = fit_stream(ViewStream.of(train), cfg)
    assert stats.while_capturing_s == 0.0
    assert all(torch.equal(p, q) for p, q in zip(a.field.parameters(), b.field.parameters()))


def test_a_streamed_fit_ends_with_the_reason_when_its_capture_fails_or_goes_silent(small_scene):
    train, _ = small_scene
    stream = _stream_of(train, 3)
    threading.Timer(0.5, lambda: stream.fail("capture: view 4 of 30: arm stopped")).start()
    t0 = time.monotonic()
    with pytest.raises(CaptureAbandoned, match="arm stopped"):
        fit_stream(stream, FitConfig(max_iterations=1000, image_scale=0.25, streaming_budget_fraction=1.0))
    assert time.monotonic() - t0 < 10.0
    with pytest.raises(CaptureAbandoned, match="no view landed in 1 s after view 3"):
        fit_stream(_stream_of(train, 3), FitConfig(max_iterations=5, image_scale=0.25, stream_silence_s=1.0))
    with pytest.raises(CaptureAbandoned, match="no views"):
        empty = ViewStream()
        empty.finish()
        fit_stream(empty, FitConfig(max_iterations=5))


def test_a_view_that_cannot_join_the_stream_fails_it():
    good = _good()
    stream = _stream_of(good, 1)
    with pytest.raises(ValueError, match="intrinsics differ"):
        stream.add(np.zeros((24, 32, 3), np.uint8), np.eye(4), CameraIntrinsics(32, 24, 10.0, 10.0, 16.0, 12.0))
    with pytest.raises(CaptureAbandoned, match="intrinsics differ"):
        stream.views_after(1)
    bad_pose = ViewStream()
    with pytest.raises(ValueError, match="not finite"):
        bad_pose.add(good.images[0], np.full((4, 4), np.nan), good.intrinsics)
