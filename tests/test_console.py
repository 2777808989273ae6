"""The operator console in a real browser (headless Chromium) against the sim cell, every node its
own process: live joint states, a kit cycle started from the button with its stages and result,
Stop mid-cycle stopping the arm (seen on ``/joint_states``), and errors shown on the page.
Screenshots go to ``data/test-artifacts/console/``.
"""

from __future__ import annotations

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
from graph_client import TopicRecorder, call, start_graph
from playwright.sync_api import expect
from sensor_msgs.msg import JointState

from mira_bringup.executables import config_file, resolve_executable
from mira_bringup.processes import NodeSpec
from mira_interfaces.srv import InjectFault, ResetTask
from mira_policy.agent import AgentConfig, MiraAgent
from mira_policy.checkpoints import checkpoint_digest, shipped_checkpoint, write_run_info
from mira_policy.models import FCNConfig, PickConfig
from mira_policy.training import save_checkpoint

pytestmark = pytest.mark.graph
NODES = ["sim_bridge", "capture_node", "nerf_node", "policy_node", "executor_node"]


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
        deadline = time.monotonic() + 400.0
        while time.monotonic() < deadline:
            stage = page.locator("#stage").inner_text()
            if not seen or seen[-1] != stage:
                seen.append(stage)
                if stage == "fitting":
                    screenshot(page, "cycle-fitting")
            if stage.startswith("done"):
                break
            time.sleep(0.1)
        assert {"capturing", "fitting", "picking", "placing"} <= set(seen), seen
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
            assert joints.wait_for(lambda m: bool(m) and joint_speed(m[-1]) > 0.05, 30.0), "the arm never moved"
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
