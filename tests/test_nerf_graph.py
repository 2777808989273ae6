"""Bridge, capture node and NeRF node as separate processes; fit and render called from this one."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from graph_client import call, start_graph

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeSpec
from mira_common.action_call import run_action
from mira_common.fit_budget import FitBudget
from mira_common.ros_conversions import capture_set_from_msg, capture_set_to_msg, image_from_msg, pose_to_msg
from mira_common.views import orthographic_view
from mira_interfaces.action import Capture, FitScene
from mira_interfaces.srv import LoadScene, RenderViews, ResetTask, SaveScene
from mira_sim_bridge.cell import SimCell
from mira_sim_bridge.layouts import reset_solvable_task

pytestmark = pytest.mark.graph
SEED = 5
# An iteration budget, so the fit (and what it is judged on) does not depend on how fast or loaded
# the machine is: a 20 s budget gave ~100 iterations on a quiet machine but too few for the table's
# depth on a slower one running a training job. The time limit only guards against a hung fit.
FIT_BUDGET = FitBudget(seconds=150.0, iterations=100)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cell-data")


@pytest.fixture(scope="module")
def cell(client_node, data_dir):
    params = [config_file("cell.yaml")]
    specs = [
        NodeSpec("mira_sim_bridge", "sim_bridge", "sim_bridge", parameter_files=params),
        NodeSpec("mira_perception", "capture_node", "capture_node", parameter_files=params),
        NodeSpec(
            "mira_perception",
            "nerf_node",
            "nerf_node",
            parameter_files=params,
            parameters={"max_scenes": 2, "data_dir": str(data_dir)},
        ),
    ]
    group = start_graph(specs)
    yield group
    group.stop()


@pytest.fixture(scope="module")
def fitted(client_node, cell):
    request = ResetTask.Request(task="block-insertion", seed=SEED, distribution="in-distribution")
    assert call(client_node, ResetTask, "/mira_sim/reset_task", request, 30.0).success
    capture = run_action(client_node, Capture, "/mira/capture", Capture.Goal(), 180.0)
    assert capture.result.success, capture.result.message
    fit = run_action(
        client_node,
        FitScene,
        "/mira/fit_scene",
        FitScene.Goal(capture_set=capture.result.capture_set, **FIT_BUDGET.goal_fields()),
        FIT_BUDGET.wait_s(60.0),
    )
    assert fit.result.success, fit.result.message
    assert fit.feedback and fit.feedback[-1].iteration > 0 and fit.feedback[-1].elapsed_s > 0
    return fit.result, capture.result.capture_set


def top_down_request(scene_id: str, **overrides) -> RenderViews.Request:
    view = orthographic_view(0.0, 0.0)
    request = RenderViews.Request(
        scene_id=scene_id,
        view_poses=[pose_to_msg(view.T_base_view)],
        projection="orthographic",
        width=view.width,
        height=view.height,
        pixel_size_m=view.pixel_size_m,
        near_m=0.0,
        far_m=1.0,
    )
    for key, value in overrides.items():
        setattr(request, key, value)
    return request


def psnr_db(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(float) / 255 - b.astype(float) / 255) ** 2)
    return float(10 * np.log10(1.0 / mse))


def test_the_node_fits_a_capture_and_serves_renders_to_another_process(client_node, fitted):
    fit, _ = fitted
    assert fit.iterations == FIT_BUDGET.iterations and fit.fit_s <= FIT_BUDGET.seconds + 10
    response = call(client_node, RenderViews, "/mira/render_views", top_down_request(fit.scene_id), 60.0)
    assert response.success, response.message
    assert response.rgb[0].encoding == "rgb8" and response.depth[0].encoding == "32FC1"
    rgb, depth = image_from_msg(response.rgb[0]), image_from_msg(response.depth[0])
    assert rgb.shape == (160, 320, 3) and depth.shape == (160, 320)
    valid = np.isfinite(depth)
    assert valid.any() and rgb.std() > 5.0  # a rendered scene, not an empty or constant image
    assert np.all((depth[valid] >= 0.0) & (depth[valid] <= 1.0))  # metres from the view plane, within near..far
    # Quality against pybullet's truth for the same scene and view. With the table-plane prior 20 s
    # fits hit 95-100 % of the top-down pixels with a ~1-2 mm median depth error (bench/nerf.py); the
    # bounds leave room for a loaded CI machine but fail a fit that explains the table with haze.
    view = orthographic_view(0.0, 0.0)
    with SimCell() as truth:
        reset_solvable_task(truth, "block-insertion", SEED, "in-distribution")  # the bridge's scene
        rgb_true, depth_true = truth.render_orthographic(
            view.T_base_view, view.width, view.height, view.pixel_size_m, 0.0, 1.0
        )
    error_mm = np.abs(depth[valid] - depth_true[valid]) * 1e3
    psnr = psnr_db(rgb, rgb_true)
    print(f"valid {valid.mean():.0%}, median depth error {np.median(error_mm):.1f} mm, PSNR {psnr:.1f} dB")
    assert valid.mean() > 0.9
    assert np.median(error_mm) < 10.0  # PSNR is printed only: a flat table-coloured image already scores ~15 dB


def test_bad_requests_get_reasons_and_the_node_keeps_serving(client_node, fitted, cell):
    fit, capture_msg = fitted
    bad = {
        "unknown scene id": top_down_request("scene-9999"),
        "NaN": top_down_request(fit.scene_id),
        "exceeds the limit": top_down_request(fit.scene_id, width=20000, height=2000),
        "projection": top_down_request(fit.scene_id, projection="fisheye"),
        "pixel_size_m": top_down_request(fit.scene_id, pixel_size_m=0.0),
    }
    bad["NaN"].view_poses[0].position.x = float("nan")
    for reason, request in bad.items():
        response = call(client_node, RenderViews, "/mira/render_views", request, 30.0)
        assert not response.success and reason in response.message, (reason, response.message)
    empty = run_action(client_node, FitScene, "/mira/fit_scene", FitScene.Goal(), 30.0)
    assert not empty.result.success and "empty" in empty.result.message
    capture = capture_set_from_msg(capture_msg)
    mismatched = capture_set_to_msg(capture)
    mismatched.camera_info.width = 320
    result = run_action(client_node, FitScene, "/mira/fit_scene", FitScene.Goal(capture_set=mismatched), 30.0).result
    assert not result.success and "does not match intrinsics" in result.message
    nan_pose = capture_set_to_msg(capture)
    nan_pose.camera_poses[3].orientation.w = float("nan")
    result = run_action(client_node, FitScene, "/mira/fit_scene", FitScene.Goal(capture_set=nan_pose), 30.0).result
    assert not result.success and "camera pose 3" in result.message
    # Still serving: a valid render succeeds.
    assert call(client_node, RenderViews, "/mira/render_views", top_down_request(fit.scene_id), 60.0).success
    assert cell["nerf_node"].running()


def test_a_saved_scene_loads_back_and_renders_the_same(client_node, fitted, cell, data_dir):
    fit, _ = fitted
    tmp_path = data_dir
    path = tmp_path / "fits" / "seed-5.scene"
    saved = call(
        client_node, SaveScene, "/mira/save_scene",
        SaveScene.Request(scene_id=fit.scene_id, path=str(path), info_json='{"fit_id": "f1"}'), 60.0,
    )  # fmt: skip
    assert saved.success, saved.message
    assert path.is_file() and saved.size_bytes == path.stat().st_size
    loaded = call(client_node, LoadScene, "/mira/load_scene", LoadScene.Request(path=str(path)), 60.0)
    assert loaded.success, loaded.message
    assert loaded.scene_id != fit.scene_id
    info = json.loads(loaded.info_json)
    assert info["fit_id"] == "f1" and info["iterations"] == fit.iterations
    assert info["final_psnr_db"] == pytest.approx(fit.final_psnr_db, abs=1e-3)
    renders = [
        call(client_node, RenderViews, "/mira/render_views", top_down_request(scene_id), 60.0)
        for scene_id in (fit.scene_id, loaded.scene_id)
    ]
    assert all(r.success for r in renders)
    a, b = (image_from_msg(r.rgb[0]) for r in renders)
    assert a.std() > 5.0 and np.array_equal(a, b)
    a, b = (image_from_msg(r.depth[0]) for r in renders)
    assert np.array_equal(a, b, equal_nan=True)

    junk = tmp_path / "junk.scene"
    junk.write_text("not a scene")
    refused = {
        "unknown scene id": (SaveScene, "/mira/save_scene", SaveScene.Request(scene_id="scene-9999", path=str(path))),
        "no path": (SaveScene, "/mira/save_scene", SaveScene.Request(scene_id=fit.scene_id)),
        "JSON object": (
            SaveScene, "/mira/save_scene", SaveScene.Request(scene_id=fit.scene_id, path=str(path), info_json="[1]")
        ),
        "save failed": (
            SaveScene, "/mira/save_scene", SaveScene.Request(scene_id=fit.scene_id, path=str(junk / "under-a-file"))
        ),
        "no scene file": (LoadScene, "/mira/load_scene", LoadScene.Request(path=str(tmp_path / "missing.scene"))),
        "not a readable scene file": (LoadScene, "/mira/load_scene", LoadScene.Request(path=str(junk))),
        # Paths confined to the node's data directory: names under it, nothing outside.
        "path: '../out.scene' is outside": (
            SaveScene, "/mira/save_scene", SaveScene.Request(scene_id=fit.scene_id, path="../out.scene")
        ),
        "is outside the cell's data directory": (
            SaveScene, "/mira/save_scene",
            SaveScene.Request(scene_id=fit.scene_id, path=str(data_dir.parent / "out.scene")),
        ),
        "path: '/etc/hostname' is outside": (LoadScene, "/mira/load_scene", LoadScene.Request(path="/etc/hostname")),
        "capture_dir: '/tmp' is outside": (
            FitScene, "/mira/fit_scene", FitScene.Goal(capture_dir="/tmp")
        ),
    }  # fmt: skip
    for reason, (srv, name, request) in refused.items():
        if srv is FitScene:
            response = run_action(client_node, srv, name, request, 30.0).result
        else:
            response = call(client_node, srv, name, request, 30.0)
        assert not response.success and reason in response.message, (reason, response.message)
    assert not (data_dir.parent / "out.scene").exists()
    # A name is a path under the data directory.
    by_name = SaveScene.Request(scene_id=fit.scene_id, path="fits/by-name.scene")
    assert call(client_node, SaveScene, "/mira/save_scene", by_name, 60.0).success
    assert (data_dir / "fits" / "by-name.scene").is_file()
    assert path.is_file() and json.loads(loaded.info_json)["fit_id"] == "f1"  # the good file is untouched
    assert call(client_node, RenderViews, "/mira/render_views", top_down_request(loaded.scene_id), 60.0).success
    assert cell["nerf_node"].running()


def test_a_fit_streamed_from_the_capture_starts_on_its_first_views(client_node, cell):
    """The capture node publishes each view as it lands, the NeRF node fits while they come: the
    fit is under way before the capture ends, and its scene holds every view."""
    request = ResetTask.Request(task="block-insertion", seed=SEED + 2, distribution="in-distribution")
    assert call(client_node, ResetTask, "/mira_sim/reset_task", request, 30.0).success
    fit_box: dict = {}
    first_feedback: list[float] = []

    def fit() -> None:
        goal = FitScene.Goal(stream_id="test-stream-1", **FIT_BUDGET.goal_fields())
        fit_box["outcome"] = run_action(
            client_node, FitScene, "/mira/fit_scene", goal, FIT_BUDGET.wait_s(240.0),
            lambda fb, _h: first_feedback.append(time.monotonic()) if not first_feedback else None,
        )  # fmt: skip

    fitter = threading.Thread(target=fit)
    fitter.start()
    capture = run_action(client_node, Capture, "/mira/capture", Capture.Goal(stream_id="test-stream-1"), 180.0)
    capture_ended = time.monotonic()
    fitter.join(FIT_BUDGET.wait_s(240.0))
    assert capture.result.success, capture.result.message
    fit_result = fit_box["outcome"].result
    assert fit_result.success, fit_result.message
    assert first_feedback and first_feedback[0] < capture_ended - 2.0  # the views landed one by one
    assert fit_result.iterations == FIT_BUDGET.iterations and "30 views" in fit_result.message
    rendered = call(client_node, RenderViews, "/mira/render_views", top_down_request(fit_result.scene_id), 60.0)
    assert rendered.success and image_from_msg(rendered.rgb[0]).std() > 5.0


def test_a_streamed_fit_ends_with_its_capture_and_can_be_cancelled(client_node, cell):
    """A capture refused before it moves ends its stream with the reason; a fit whose capture never
    comes is cancelled; the node then fits the next capture as usual."""
    fit_box: dict = {}

    def fit(stream_id: str, on_feedback=None) -> threading.Thread:
        goal = FitScene.Goal(stream_id=stream_id, **FIT_BUDGET.goal_fields())
        thread = threading.Thread(
            target=lambda: fit_box.update(
                {stream_id: run_action(client_node, FitScene, "/mira/fit_scene", goal, 120.0, on_accepted=on_feedback)}
            )
        )
        thread.start()
        return thread

    refused_fit = fit("test-stream-refused")
    capture = run_action(
        client_node, Capture, "/mira/capture", Capture.Goal(stream_id="test-stream-refused", save_dir="../out"), 60.0
    )
    assert not capture.result.success
    refused_fit.join(30.0)
    result = fit_box["test-stream-refused"].result
    assert not result.success and "capture failed: capture refused" in result.message, result.message

    handles: list = []
    t0 = time.monotonic()
    waiting_fit = fit("test-stream-never", handles.append)
    while not handles and time.monotonic() - t0 < 20.0:
        time.sleep(0.1)
    time.sleep(1.0)
    assert handles and waiting_fit.is_alive()
    handles[0].cancel_goal_async()
    waiting_fit.join(15.0)
    outcome = fit_box["test-stream-never"]
    assert outcome.status == GoalStatus.STATUS_CANCELED and "cancelled" in outcome.result.message
    assert time.monotonic() - t0 < 30.0 and cell["nerf_node"].running()
