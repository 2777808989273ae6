"""The operator console in a real browser (headless Chromium) against the sim cell, every node its
own process: live joint states, a kit cycle started from the button with its stages and result,
Stop mid-cycle stopping the arm (seen on ``/joint_states``), a demonstration taught by clicking on
rendered views (the oracle's poses, projected into the views, stand in for the person's eye), and
errors shown on the page.
Screenshots go to ``data/test-artifacts/console/``.
"""

from __future__ import annotations

import math
import os
import re
import socket
import subprocess
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
import torch
from browser import browser, screenshot
from geometry_msgs.msg import Pose
from graph_client import TopicRecorder, call, start_graph
from playwright.sync_api import expect
from sensor_msgs.msg import JointState

from mira_bringup.executables import config_file, resolve_executable
from mira_bringup.processes import NodeSpec
from mira_common.ros_conversions import pose_to_msg, transform_from_msg
from mira_common.views import orthographic_view
from mira_interfaces.srv import (
    AbandonScene,
    DeleteDemonstration,
    GetOraclePoses,
    InjectFault,
    MoveTool,
    PinScene,
    PixelToPose,
    RecordDemonstration,
    ResetTask,
)
from mira_policy.agent import AgentConfig, MiraAgent, pose_to_pixel
from mira_policy.checkpoints import checkpoint_digest, shipped_checkpoint, write_run_info
from mira_policy.episodes import EpisodeDirectory, complete_episode_dirs, load_episode
from mira_policy.labels import demonstration_labels
from mira_policy.models import FCNConfig, PickConfig
from mira_policy.recording import demonstration_views
from mira_policy.training import save_checkpoint

pytestmark = pytest.mark.graph
NODES = ["sim_bridge", "capture_node", "nerf_node", "policy_node", "executor_node", "teach_node"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cell-data")


@pytest.fixture(scope="module")
def console(client_node, data_dir):
    params = [config_file("cell.yaml")]
    port = free_port()
    specs = [
        NodeSpec("mira_sim_bridge", "sim_bridge", "sim_bridge", parameter_files=params),
        NodeSpec("mira_perception", "capture_node", "capture_node", parameter_files=params),
        NodeSpec("mira_perception", "nerf_node", "nerf_node", parameter_files=params),
        NodeSpec(
            "mira_policy", "policy_node", "policy_node", parameter_files=params, parameters={"data_dir": str(data_dir)}
        ),
        # The shipped policy on a short fit: the cycle shows every stage and the policy's answer;
        # whether so short a fit seats the part is not this test's business.
        NodeSpec(
            "mira_executor",
            "executor_node",
            "executor_node",
            parameter_files=params,
            parameters={"fit_max_iterations": 100},
        ),
        NodeSpec(
            "mira_policy", "teach_node", "teach_node", parameter_files=params, parameters={"data_dir": str(data_dir)}
        ),
        NodeSpec(
            "mira_console",
            "console_node",
            "console_node",
            parameter_files=params,
            parameters={"port": port, "watched_nodes": NODES, "data_dir": str(data_dir)},
        ),
    ]
    group = start_graph(specs)
    request = ResetTask.Request(task="block-insertion", seed=5, distribution="in-distribution")
    assert call(client_node, ResetTask, "/mira_sim/reset_task", request, 30.0).success
    yield f"http://127.0.0.1:{port}/"
    group.stop()


def joint_speed(msg: JointState) -> float:
    return float(np.max(np.abs(msg.velocity))) if len(msg.velocity) else 0.0


def test_the_page_shows_the_cell_live(console):
    with browser() as b:
        page = b.new_page()
        page.goto(console)
        expect(page.locator("#link")).to_have_text("connected", timeout=10_000)
        for name in NODES:
            expect(page.locator(f'[data-node="{name}"]')).to_have_text("alive", timeout=10_000)
        joint = page.locator('[data-joint="shoulder_lift_joint"]')
        expect(joint).to_have_text(re.compile(r"-?\d+\.\d\d°"), timeout=10_000)
        expect(page.locator("#grasp")).to_have_text("empty", timeout=10_000)
        expect(page.locator("#camera-age")).to_have_text(re.compile(r"frame \d+\.\d s old"), timeout=15_000)
        expect(page.locator("#sim-tools")).to_be_visible()
        expect(page.locator("#robot")).to_have_text("normal, program running, speed 100 %", timeout=10_000)
        expect(page.locator("#recover")).to_be_hidden()
        # the policy node's models (/mira/policy_models), and the kit cycle offers them
        sha = checkpoint_digest(shipped_checkpoint("block-insertion", 10).read_bytes())
        expect(page.locator("#models")).to_have_text(
            re.compile(rf"^block-insertion \(default\): step \d+, {sha}, orthographic$"), timeout=10_000
        )
        expect(page.locator("#kit-task option")).to_have_text(["default", "block-insertion"])
        screenshot(page, "cell")


def test_a_protective_stop_shows_and_recover_brings_the_robot_back(console, client_node):
    with browser() as b:
        page = b.new_page()
        page.goto(console)
        expect(page.locator("#robot")).to_contain_text("normal", timeout=10_000)
        fault = InjectFault.Request(fault="protective_stop", duration_s=1.0)
        assert call(client_node, InjectFault, "/mira_sim/inject_fault", fault, 10.0).success
        expect(page.locator("#robot")).to_have_text(re.compile(r"^protective_stop, program stopped"), timeout=10_000)
        screenshot(page, "protective-stop")
        page.click("#recover")
        expect(page.locator("#robot")).to_have_text("normal, program running, speed 100 %", timeout=20_000)
        expect(page.locator("#recover")).to_be_hidden()


def test_a_bad_request_shows_an_error_and_the_console_keeps_serving(console):
    with browser() as b:
        page = b.new_page()
        page.goto(console)
        expect(page.locator("#link")).to_have_text("connected", timeout=10_000)
        page.fill("#seed", "")
        page.click("#reset")
        expect(page.locator("#error")).to_contain_text("seed must be an integer", timeout=10_000)
        page.fill("#seed", "7")
        page.click("#reset")
        expect(page.locator("#error")).to_be_hidden(timeout=30_000)
        screenshot(page, "error")


def test_a_kit_cycle_from_the_button_shows_its_stages_the_policys_answer_and_the_result(console, client_node):
    with browser() as b:
        page = b.new_page()
        page.goto(console)
        expect(page.locator("#link")).to_have_text("connected", timeout=10_000)
        page.click("#kit")
        seen: list[str] = []
        live_curve = False  # the fit's PSNR curve drawn while it runs
        deadline = time.monotonic() + 400.0
        while time.monotonic() < deadline:
            stage = page.locator("#stage").inner_text()
            if not seen or seen[-1] != stage:
                seen.append(stage)
                if stage == "fitting":
                    screenshot(page, "cycle-fitting")
            if stage == "fitting" and not live_curve:
                live_curve = page.locator("#psnr-info").inner_text().startswith("fitting (kit cycle): iteration")
            if stage.startswith("done"):
                break
            time.sleep(0.1)
        assert {"capturing", "fitting", "picking", "placing"} <= set(seen), seen
        assert live_curve, "no PSNR curve while fitting"
        assert seen[-1].startswith("done"), seen
        result = page.locator("#result")
        expect(result).to_contain_text("fit")
        expect(result).not_to_contain_text("[node_left]")
        expect(result).not_to_contain_text("[no_answer]")
        expect(result).not_to_contain_text("[topic_stalled]")
        for name in ("pick_view", "pick_value", "place_view", "place_value"):
            picture = page.locator(f'img[data-picture="{name}"]')
            expect(picture).to_be_visible()
            loaded = picture.evaluate("img => img.complete && img.naturalWidth")
            assert loaded == 320, f"{name}: {loaded}"  # the policy's view width
        expect(page.locator("#history img.thumb")).to_have_count(1)
        screenshot(page, "cycle-result")
        # the scene panel: the 30 captured images and the whole fit's curve, from /mira/scene_info
        expect(page.locator("#thumbnails img")).to_have_count(30, timeout=15_000)
        page.wait_for_function(
            "Array.from(document.querySelectorAll('#thumbnails img')).every(i => i.naturalWidth === 96)"
        )
        points = page.locator("#psnr-curve polyline").get_attribute("points").split()
        assert len(points) >= 5, points
        expect(page.locator("#psnr-info")).to_contain_text(
            re.compile(r"^scene-\d+: iteration 100, training PSNR \d+\.\d dB$")
        )
        screenshot(page, "scene-captures")
        # The history survives a reload of the page.
        page.reload()
        expect(page.locator("#history img.thumb")).to_have_count(1, timeout=10_000)


def test_the_scene_browser_renders_the_last_cycles_scene_at_any_grid_tilt(console):
    with browser() as b:
        page = b.new_page()
        page.goto(console)
        expect(page.locator("#link")).to_have_text("connected", timeout=10_000)
        page.locator("#roll").fill("18")
        page.locator("#pitch").fill("-27")
        page.click("#render")
        expect(page.locator("#render-info")).to_contain_text("roll 18 deg, pitch -27 deg", timeout=60_000)
        for kind in ("rgb", "depth"):
            picture = page.locator(f"#render-{kind}")
            expect(picture).to_be_visible()
            page.wait_for_function(f"document.getElementById('render-{kind}').naturalWidth === 320")
        screenshot(page, "scene")


def test_stop_mid_cycle_stops_the_arm(console, client_node):
    joints = TopicRecorder(client_node, JointState, "/joint_states", depth=200)
    try:
        with browser() as b:
            page = b.new_page()
            page.goto(console)
            expect(page.locator("#link")).to_have_text("connected", timeout=10_000)
            page.click("#kit")
            expect(page.locator("#stage")).to_have_text("capturing", timeout=30_000)
            moved = joints.wait_for(lambda m: bool(m) and joint_speed(m[-1]) > 0.05, 30.0)
            assert moved, f"the arm never moved; the page: {page.locator('#stage').inner_text()!r}, " + repr(
                page.locator("#result").inner_text()
            )
            page.click("#stop")
            stopped_at = time.monotonic()
            assert joints.wait_for(lambda m: bool(m) and joint_speed(m[-1]) < 1e-3, 2.0), "the arm still moves"
            assert time.monotonic() - stopped_at < 2.0
            expect(page.locator("#stage")).to_have_text("done: failed", timeout=30_000)
            expect(page.locator("#result")).to_contain_text("[cancelled]")
            screenshot(page, "stopped")
    finally:
        joints.close()


def test_the_models_panel_lists_checkpoints_on_disk_and_switches_the_served_one(console, data_dir):
    # a model make_model would have written under the cell's data (small networks: any answer will do)
    out = data_dir / "checkpoints" / "block-insertion-taught-2demos"
    out.mkdir(parents=True)
    torch.manual_seed(0)
    config = AgentConfig(pick=PickConfig(FCNConfig(out_channels=1, base_width=4, levels=2)))
    agent = MiraAgent(config)
    save_checkpoint(out / "last.pt", agent, torch.optim.Adam(agent.parameters()), 0, np.random.default_rng(0))
    write_run_info(out, {"command": "test", "task": "block-insertion", "recipe_name": "mira"}, config)
    (out / "MODEL_CARD.md").write_text("# block-insertion, 2 demonstrations\n")
    taught = checkpoint_digest((out / "last.pt").read_bytes())
    shipped = checkpoint_digest(shipped_checkpoint("block-insertion", 10).read_bytes())
    with browser() as b:
        page = b.new_page()
        page.goto(console)
        row = page.locator('[data-model="block-insertion-taught-2demos"]')
        expect(row).to_contain_text(taught, timeout=15_000)
        expect(page.locator('[data-model="block-insertion-10demos"]')).to_contain_text("served", timeout=10_000)
        href = row.locator("a.card").get_attribute("href")  # the page links the card
        with urllib.request.urlopen(f"{console.rstrip('/')}{href}", timeout=10) as answer:
            assert answer.read().decode().startswith("# block-insertion, 2 demonstrations")
        row.locator("button").click()
        expect(page.locator("#models")).to_contain_text(f"block-insertion (default): step 0, {taught}", timeout=20_000)
        expect(row).to_contain_text("served")
        screenshot(page, "models")
        page.locator('[data-model="block-insertion-10demos"] button').click()  # back to the shipped model
        expect(page.locator("#models")).to_contain_text(shipped, timeout=20_000)


def test_a_public_address_needs_a_token(tmp_path):
    executable = str(resolve_executable("mira_console", "console_node"))
    refused = subprocess.run(
        [executable, "--ros-args", "-p", "host:=0.0.0.0", "-p", "port:=0"], capture_output=True, text=True, timeout=60
    )
    assert refused.returncode == 2 and "token" in refused.stderr, refused.stderr
    port = free_port()
    process = subprocess.Popen(
        [executable, "--ros-args", "-p", "host:=0.0.0.0", "-p", f"port:={port}", "-p", "token:=s3cret",
         "-p", f"data_dir:={tmp_path}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 30.0
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2.0)
                raise AssertionError("the page was served without the token")
            except urllib.error.HTTPError as err:
                assert err.code == 401
                break
            except (ConnectionError, urllib.error.URLError):
                assert time.monotonic() < deadline, "the console never listened"
                time.sleep(0.2)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/?token=s3cret", timeout=5.0) as answer:
            assert answer.status == 200 and b"MIRA cell" in answer.read()
    finally:
        process.terminate()
        process.wait(15)


GRID_STEP_DEG = 9.0  # the 11 x 11 grid's spacing over +-45 deg, the scene browser's slider steps


def nearest_grid_view(view) -> tuple[float, float]:
    """(roll, pitch) in degrees of the grid view nearest ``view`` (what a person would pick)."""
    return tuple(
        float(np.clip(GRID_STEP_DEG * round(math.degrees(a) / GRID_STEP_DEG), -45, 45)) + 0.0  # no -0
        for a in (view.roll_rad, view.pitch_rad)
    )


def render_on_page(page, roll_deg: float, pitch_deg: float) -> None:
    page.locator("#roll").fill(f"{roll_deg:g}")
    page.locator("#pitch").fill(f"{pitch_deg:g}")
    page.click("#render")
    expect(page.locator("#render-info")).to_contain_text(
        f"roll {roll_deg:g} deg, pitch {pitch_deg:g} deg", timeout=60_000
    )
    page.wait_for_function("document.getElementById('render-rgb').naturalWidth === 320")


def click_on_view(page, roll_deg: float, pitch_deg: float, T_base_tip: np.ndarray) -> None:
    """Click the rendered view where the tip projects (the image is shown at its own size: one CSS
    pixel per view pixel, pixel centres at integer coordinates)."""
    u, v, _ = orthographic_view(math.radians(roll_deg), math.radians(pitch_deg)).point_to_pixel(T_base_tip[:3, 3])
    page.locator("#render-rgb").click(position={"x": u + 0.5, "y": v + 0.5})


def tip_error_mm(T: np.ndarray, T_oracle: np.ndarray) -> tuple[float, float, float]:
    """(total, along the oracle's tool axis, across it) of a tip's position error, mm."""
    error = T[:3, 3] - T_oracle[:3, 3]
    along = float(error @ T_oracle[:3, 2])
    across = float(np.linalg.norm(error - along * T_oracle[:3, 2]))
    return round(1e3 * float(np.linalg.norm(error)), 2), round(1e3 * along, 2), round(1e3 * across, 2)


def axis_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip(np.dot(a, b), -1.0, 1.0))))


def expect_done(page, stage: str, timeout_ms: float) -> None:
    """Wait for a teach stage to end; a failure says the node's reason."""
    status = page.locator("#teach-status")
    expect(status).to_have_text(re.compile(rf"^{stage} (done|failed)$"), timeout=timeout_ms)
    assert status.inner_text() == f"{stage} done", page.locator("#teach-detail").inner_text()


@pytest.mark.timeout(1200)  # the cycle's 800-iteration fit and 122 views rendered for the episode
def test_a_demonstration_is_taught_by_clicking_on_rendered_views(console, client_node, data_dir):
    reset = ResetTask.Request(task="block-insertion", seed=17, distribution="in-distribution")
    assert call(client_node, ResetTask, "/mira_sim/reset_task", reset, 30.0).success
    oracle = call(client_node, GetOraclePoses, "/mira_sim/oracle", GetOraclePoses.Request(), 10.0)
    # The oracle says where a person would click; the pick is the round cup's (no in-plane turn).
    labels = demonstration_labels(transform_from_msg(oracle.pick_pose), transform_from_msg(oracle.place_pose))
    dataset = data_dir / "demos" / "block-insertion-taught"
    with browser() as b:
        page = b.new_page()
        page.on("dialog", lambda dialog: dialog.accept())
        page.goto(console)
        expect(page.locator("#link")).to_have_text("connected", timeout=10_000)
        page.click("#teach-scene")
        expect(page.locator("#teach-status")).to_contain_text("scene", timeout=10_000)
        expect(page.locator("#teach-scene-id")).to_contain_text("teaching on scene-", timeout=900_000)
        expect(page.locator("#teach-status")).to_have_text("scene done")
        pick_view = nearest_grid_view(labels.pick_view)
        render_on_page(page, *pick_view)
        click_on_view(page, *pick_view, labels.T_base_tip_pick)
        expect(page.locator('[data-pose="pick"]')).to_be_visible(timeout=60_000)
        expect(page.locator("#teach-kind-place")).to_be_checked()
        place_view = nearest_grid_view(labels.place_view)
        view = orthographic_view(*(math.radians(a) for a in place_view))
        angle_deg = math.degrees(pose_to_pixel(view, labels.T_base_tip_place)[3])
        page.locator("#teach-angle").fill(f"{angle_deg:.1f}")
        render_on_page(page, *place_view)
        click_on_view(page, *place_view, labels.T_base_tip_place)
        expect(page.locator('[data-pose="place"]')).to_be_visible(timeout=60_000)
        screenshot(page, "teach-poses")
        # a click the policy node cannot turn into a pose: an error on the page, the poses kept
        page.evaluate("send('teach_click', { kind: 'pick', u: -40, v: 10 })")
        expect(page.locator("#error")).to_contain_text("outside the view", timeout=10_000)
        expect(page.locator('[data-pose="pick"]')).to_be_visible()
        # try it: the suction primitive with the taught poses, through the executor
        page.click("#teach-try")
        expect(page.locator("#teach-status")).to_have_text(re.compile(r"^try (done|failed)$"), timeout=300_000)
        tried = page.locator("#teach-detail").inner_text()
        if page.locator("#teach-status").inner_text() == "try done":
            assert tried.startswith("pick-and-place executed"), tried
        else:  # the primitive may miss with taught poses; the graph itself must not have failed
            assert "not delivered" not in tried and "left the graph" not in tried and "refused" not in tried, tried
        page.click("#teach-save")
        expect_done(page, "save", 600_000)
        expect(page.locator("#teach-scene-id")).to_have_text("no scene being taught")
        row = page.locator("#teach-episodes tr[data-episode]")
        expect(row).to_have_count(1, timeout=15_000)
        expect(row).to_contain_text("operator")
        screenshot(page, "teach-saved")
        (path,) = complete_episode_dirs(dataset)
        episode = load_episode(path, with_capture=True)
        assert episode.taught["by"] == "operator" and episode.taught["method"] == "clicked"
        assert episode.seed is None and episode.oracle is None and len(episode.capture.images) == 30
        assert episode.info["fit_iterations"] == 800  # the cycle's fit, started while the views landed
        assert episode.info["times_s"]["fit_during_capture_s"] > 0
        T_pick, T_place = (np.array(episode.taught[k]) for k in ("T_base_tip_pick", "T_base_tip_place"))
        pick = tip_error_mm(T_pick, labels.T_base_tip_pick)
        place = tip_error_mm(T_place, labels.T_base_tip_place)
        print(f"taught against the oracle (mm, total / along the tool / across it): pick {pick}, place {place}")
        # Across the tool axis a pose is where the click was; along it, it is the NeRF's surface less
        # the model's learned offset: at a pick the part's top (within 3 mm), at a place the goal's
        # rim, which the slot beside it renders less well.
        assert pick[0] < 3.0 and place[2] < 3.0 and abs(place[1]) < 6.0
        for T, T_oracle in ((T_pick, labels.T_base_tip_pick), (T_place, labels.T_base_tip_place)):
            assert axis_angle_deg(T[:3, 2], T_oracle[:3, 2]) <= GRID_STEP_DEG / 2 * math.sqrt(2) + 1e-6
        # the views collect_demos renders for those poses: the aligned pair, then grid negatives
        expected = demonstration_views(T_pick, T_place, np.random.default_rng(episode.info["negatives_seed"]), 120)
        assert episode.roles == expected.roles
        for stored, wanted in zip(episode.views, expected.views):
            assert np.allclose(stored.T_base_view, wanted.T_base_view)
        assert EpisodeDirectory(dataset, n_rotations=36)[0].pick.view_index == 0  # train takes it
        row.locator("button").click()  # delete
        expect(page.locator("#teach-episodes tr[data-episode]")).to_have_count(0, timeout=15_000)
        assert complete_episode_dirs(dataset) == []


def test_teaching_requests_that_cannot_be_met_are_refused_with_the_reason(console, client_node):
    pose = Pose()
    pose.orientation.w = 1.0
    unknown = RecordDemonstration.Request(
        scene_id="scene-9999", dataset="d", task="block-insertion", pick_pose=pose, place_pose=pose,
        taught_by="x", method="clicked",
    )  # fmt: skip
    answer = call(client_node, RecordDemonstration, "/mira/record_demonstration", unknown, 30.0)
    assert not answer.success and "not a scene being taught" in answer.message
    bad = [
        ("dataset", "../escape", "not a dataset name"),
        ("method", "guessed", "method must be one of"),
        ("taught_by", " ", "taught_by must name the operator"),
    ]
    for field, value, reason in bad:
        request = RecordDemonstration.Request(
            **{**{f: getattr(unknown, f) for f in unknown.get_fields_and_field_types()}, field: value}
        )
        answer = call(client_node, RecordDemonstration, "/mira/record_demonstration", request, 30.0)
        assert not answer.success and reason in answer.message, (field, answer.message)
    delete = DeleteDemonstration.Request(dataset="d", episode="../../etc")
    answer = call(client_node, DeleteDemonstration, "/mira/delete_demonstration", delete, 30.0)
    assert not answer.success and "not an episode name" in answer.message
    request = PixelToPose.Request(scene_id="scene-9999", kind="pick", u=10.0, v=10.0)
    answer = call(client_node, PixelToPose, "/mira/pixel_to_pose", request, 30.0)
    assert not answer.success and "unknown scene id" in answer.message
    request = PixelToPose.Request(scene_id="scene-0001", kind="grab", u=10.0, v=10.0)
    answer = call(client_node, PixelToPose, "/mira/pixel_to_pose", request, 30.0)
    assert not answer.success and "kind must be" in answer.message
    answer = call(client_node, AbandonScene, "/mira/abandon_scene", AbandonScene.Request(scene_id="scene-9999"), 30.0)
    assert not answer.success and "not a scene being taught" in answer.message
    answer = call(client_node, PinScene, "/mira/pin_scene", PinScene.Request(scene_id="scene-9999", pinned=True), 30.0)
    assert not answer.success and "unknown scene id" in answer.message


def move_hand(client_node, T_base_tip: np.ndarray) -> None:
    """The sim's stand-in for a person's hand moving the arm in freedrive."""
    answer = call(
        client_node, MoveTool, "/mira_sim/move_tool", MoveTool.Request(tip_pose=pose_to_msg(T_base_tip)), 60.0
    )
    assert answer.success and answer.position_error_m < 0.002, answer.message


def above(T_base_tip: np.ndarray, distance_m: float = 0.08) -> np.ndarray:
    T = T_base_tip.copy()
    T[:3, 3] -= distance_m * T[:3, 2]  # back along the tool axis
    return T


@pytest.mark.timeout(900)  # two captures and fits, the arm moved, 122 views rendered
def test_a_demonstration_is_taught_by_moving_the_arm_by_hand(console, client_node, data_dir):
    reset = ResetTask.Request(task="block-insertion", seed=19, distribution="in-distribution")
    assert call(client_node, ResetTask, "/mira_sim/reset_task", reset, 30.0).success
    oracle = call(client_node, GetOraclePoses, "/mira_sim/oracle", GetOraclePoses.Request(), 10.0)
    T_pick, T_place = transform_from_msg(oracle.pick_pose), transform_from_msg(oracle.place_pose)
    dataset = data_dir / "demos" / "block-insertion-freedrive"
    with browser() as b:
        page = b.new_page()
        page.goto(console)
        expect(page.locator("#link")).to_have_text("connected", timeout=10_000)
        page.fill("#teach-dataset", "block-insertion-freedrive")
        page.dispatch_event("#teach-dataset", "change")
        page.click("#teach-arm-pick")  # nothing to teach on yet
        expect(page.locator("#error")).to_contain_text("no scene to teach on", timeout=10_000)
        # a short fit: this test is about the poses, which come from the arm, not from the views
        for attempt in ("abandoned", "taught"):
            page.evaluate("send('teach_scene', { fit_iterations: 100 })")
            expect(page.locator("#teach-scene-id")).to_contain_text("teaching on scene-", timeout=600_000)
            if attempt == "abandoned":
                page.click("#teach-abandon")
                expect(page.locator("#teach-scene-id")).to_have_text("no scene being taught", timeout=10_000)
        move_hand(client_node, above(T_pick))
        move_hand(client_node, T_pick)
        page.click("#teach-arm-pick")
        expect(page.locator('[data-pose="pick"]')).to_contain_text("the arm (freedrive)", timeout=10_000)
        for T in (above(T_pick), above(T_place), T_place):
            move_hand(client_node, T)
        page.click("#teach-arm-place")
        expect(page.locator('[data-pose="place"]')).to_contain_text("the arm (freedrive)", timeout=10_000)
        move_hand(client_node, above(T_place))
        screenshot(page, "teach-freedrive")
        page.click("#teach-save")
        expect_done(page, "save", 600_000)
        expect(page.locator("#teach-episodes tr[data-episode]")).to_have_count(1, timeout=15_000)
    (path,) = complete_episode_dirs(dataset)
    episode = load_episode(path)
    assert episode.taught["method"] == "freedrive" and episode.info["fit_iterations"] == 100
    for key, T_oracle in (("T_base_tip_pick", T_pick), ("T_base_tip_place", T_place)):
        T = np.array(episode.taught[key])
        assert 1e3 * np.linalg.norm(T[:3, 3] - T_oracle[:3, 3]) < 3.0, key
        assert axis_angle_deg(T[:3, 2], T_oracle[:3, 2]) < 1.0, key


def test_the_teach_command_line_uses_the_same_services(console, data_dir):
    teach = str(resolve_executable("mira_policy", "teach"))
    env = {**os.environ, "MIRA_DATA_DIR": str(data_dir)}
    refused = subprocess.run(
        [teach, "record", "--scene", "scene-9999", "--dataset", "cli", "--task", "block-insertion", "--by", "me",
         "--pick", "0,0,100,80", "--place", "9,0,120,80,30"],
        capture_output=True, text=True, timeout=120, env=env,
    )  # fmt: skip
    assert (
        refused.returncode == 1
        and refused.stdout.startswith("pick: ")
        and "unknown scene id 'scene-9999'" in refused.stdout
    ), refused.stdout
    bad = subprocess.run([teach, "pose", "--scene", "s", "--kind", "pick", "--view", "0", "--pixel", "1,2"],
                         capture_output=True, text=True, timeout=60, env=env)  # fmt: skip
    assert bad.returncode == 2 and "--view: 2 finite numbers" in bad.stderr
    tool = subprocess.run([teach, "tool-pose"], capture_output=True, text=True, timeout=60, env=env)
    assert tool.returncode == 0 and tool.stdout.startswith("tip at ["), tool.stdout
    listed = subprocess.run([teach, "list", "--dataset", "block-insertion-freedrive"], capture_output=True, text=True,
                            timeout=60, env=env)  # fmt: skip
    assert listed.returncode == 0 and "episodes in" in listed.stdout
    if (data_dir / "demos" / "block-insertion-freedrive").is_dir():  # the freedrive test ran before
        assert "taught by operator" in listed.stdout and "(freedrive)" in listed.stdout
