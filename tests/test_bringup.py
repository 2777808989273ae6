"""The pip environment's stand-ins for ros2 run / ros2 launch, the parameter file and the docker files."""

from __future__ import annotations

import ast
import dataclasses
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from mira_bringup.executables import resolve_executable
from mira_bringup.processes import NodeSpec, ProcessGroup
from mira_bringup.stack import STACK_NAMES, node_instance, stack_nodes, stack_with, wrist_camera_info_url

ROOT = Path(__file__).resolve().parents[1]


def test_ros2_run_resolves_through_the_ament_index():
    path = resolve_executable("mira_sim_bridge", "sim_bridge")
    assert path.parts[-3:] == ("lib", "mira_sim_bridge", "sim_bridge")
    with pytest.raises(LookupError, match="not found in the ament index"):
        resolve_executable("no_such_package", "x")
    with pytest.raises(LookupError, match="has \\["):
        resolve_executable("mira_sim_bridge", "no_such_exe")


def test_ros2_shim_reports_bad_usage_and_unknown_executables():
    shim = shutil.which("ros2")
    assert shim, "env.sh puts a ros2 command on PATH"
    bad = subprocess.run([shim, "launch", "x"], capture_output=True, text=True, timeout=30)
    assert bad.returncode == 2 and "usage" in bad.stderr
    unknown = subprocess.run([shim, "run", "mira_sim_bridge", "nope"], capture_output=True, text=True, timeout=30)
    assert unknown.returncode == 1 and "no executable 'nope'" in unknown.stderr


def test_parameter_file_covers_every_node_of_every_stack(tmp_path, monkeypatch):
    monkeypatch.setenv("MIRA_DATA_DIR", str(tmp_path))  # a cell not calibrated yet
    for stack in STACK_NAMES:
        for spec in stack_nodes(stack):
            params = {}
            for path in spec.parameter_files:
                params.update(yaml.safe_load(Path(path).read_text()))
            assert spec.name in params, f"{spec.name} has no section in {spec.parameter_files}"
            assert "ros__parameters" in params[spec.name]
            resolve_executable(spec.package, spec.executable)
    assert [s.name for s in stack_nodes("real")] == [
        "capture_node",
        "nerf_node",
        "policy_node",
        "executor_node",
        "ur_io_adapter",
        "teach_node",
        "console_node",
    ]  # no simulator on the real cell
    assert stack_nodes("real")[0].parameter_files[-1].name == "real_cell.yaml"


def test_the_real_stack_loads_the_cells_calibration_on_top(tmp_path, monkeypatch):
    from mira_perception.calibration.files import HAND_EYE_FILE, hand_eye_parameters

    monkeypatch.setenv("MIRA_DATA_DIR", str(tmp_path))
    hand_eye = tmp_path / "calibration" / HAND_EYE_FILE
    hand_eye.parent.mkdir()
    hand_eye.write_text(yaml.safe_dump(hand_eye_parameters(np.eye(4))))
    (capture,) = [spec for spec in stack_nodes("real") if spec.name == "capture_node"]
    assert [Path(f).name for f in capture.parameter_files] == ["cell.yaml", "real_cell.yaml", HAND_EYE_FILE]
    assert capture.parameter_files[-1] == hand_eye
    assert hand_eye not in stack_nodes("sim-full")[1].parameter_files  # the sim cell knows its own camera
    assert wrist_camera_info_url() == "package://mira_bringup/config/wrist_camera.yaml"
    (tmp_path / "calibration" / "wrist_camera.yaml").write_text("image_width: 640\n")
    assert wrist_camera_info_url() == f"file://{tmp_path.resolve()}/calibration/wrist_camera.yaml"


def processes_in_domain(domain: str) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            env = (entry / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if f"ROS_DOMAIN_ID={domain}".encode() in env and b"MIRA_STACK_TEST=1" in env:
            pids.append(int(entry.name))
    return pids


@pytest.mark.graph
def test_stack_starts_the_nodes_and_stops_them_all_on_sigint():
    domain = str(int(os.environ["ROS_DOMAIN_ID"]) + 50)
    env = {**os.environ, "ROS_DOMAIN_ID": domain, "MIRA_STACK_TEST": "1"}
    stack = subprocess.Popen(
        [sys.executable, "-m", "mira_bringup.stack", "sim-capture"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        output = ""
        while "capture node ready" not in output or "sim cell ready" not in output:
            assert time.monotonic() < deadline, output
            output += stack.stdout.readline()
        assert len(processes_in_domain(domain)) >= 3  # the stack and its two nodes
        stack.send_signal(signal.SIGINT)
        rest, _ = stack.communicate(timeout=30)
        assert stack.returncode == 0, output + rest
        assert "stopped" in rest
        time.sleep(0.5)
        assert processes_in_domain(domain) == [], "orphan node processes left behind"
    finally:
        if stack.poll() is None:
            os.killpg(stack.pid, signal.SIGKILL)


@pytest.mark.graph
def test_stack_starts_a_node_that_died_again_and_leaves_the_others_running():
    domain = str(int(os.environ["ROS_DOMAIN_ID"]) + 51)
    env = {**os.environ, "ROS_DOMAIN_ID": domain, "MIRA_STACK_TEST": "1"}
    stack = subprocess.Popen(
        [sys.executable, "-m", "mira_bringup.stack", "sim-capture"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    lines: list[str] = []

    def read_until(text: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not any(text in line for line in lines):
            assert time.monotonic() < deadline, f"no {text!r} within {timeout_s:.0f} s:\n" + "".join(lines[-40:])
            lines.append(stack.stdout.readline())

    try:
        read_until("capture node ready", 60)
        read_until("sim cell ready", 60)
        bridge = next(
            p for p in processes_in_domain(domain) if b"sim_bridge" in Path(f"/proc/{p}/cmdline").read_bytes()
        )
        capture = next(
            p for p in processes_in_domain(domain) if b"capture_node" in Path(f"/proc/{p}/cmdline").read_bytes()
        )
        os.kill(capture, signal.SIGKILL)
        n = len(lines)
        read_until("capture_node exited (code -9); starting it again", 30)
        del lines[:n]
        read_until("capture node ready", 60)  # the new one
        assert stack.poll() is None, "the stack stopped"
        assert Path(f"/proc/{bridge}").exists(), "the bridge was stopped with the node that died"
        again = [p for p in processes_in_domain(domain) if b"capture_node" in Path(f"/proc/{p}/cmdline").read_bytes()]
        assert again and capture not in again
        stack.send_signal(signal.SIGINT)
        stack.communicate(timeout=30)
        assert stack.returncode == 0
    finally:
        if stack.poll() is None:
            os.killpg(stack.pid, signal.SIGKILL)


class StubbornProcess(NodeSpec):
    """A real process that ignores SIGINT, as a node busy in a long render sometimes does."""

    def command(self) -> list[str]:
        script = "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); print('ready', flush=True); time.sleep(120)"
        return [sys.executable, "-c", script]


def test_a_group_stops_its_nodes_together_not_one_after_another():
    group = ProcessGroup([StubbornProcess("none", "stubborn", name=f"stubborn{i}") for i in range(3)], echo=False)
    group.start()
    try:
        group.wait_ready(30.0)
        t0 = time.monotonic()
        codes = group.stop(timeout_s=1.0)
        elapsed = time.monotonic() - t0
    finally:
        for node in group.nodes.values():
            node.signal_group(signal.SIGKILL)
    assert all(code == -signal.SIGKILL for code in codes.values()), codes
    # one after another: 3 x (1 + 0.5) = 4.5 s of SIGINT waits before the kills; together 1.5 s
    # (plus `fastdds shm clean`)
    assert elapsed < 4.0, f"stopping took {elapsed:.1f} s"


def test_dockerfile_passes_hadolint():
    result = subprocess.run(["hadolint", str(ROOT / "docker/Dockerfile")], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr


def test_compose_services_run_executables_and_files_that_exist():
    compose = yaml.safe_load((ROOT / "docker/compose.yaml").read_text())
    assert compose["services"]
    install = Path(os.environ["COLCON_PREFIX_PATH"].split(":")[0]) if "COLCON_PREFIX_PATH" in os.environ else None
    for name, service in compose["services"].items():
        command = service["command"]
        assert command[:2] == ["ros2", "run"], name
        resolve_executable(command[2], command[3])
        assert service["environment"]["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
        if "--params-file" in command and install is not None:
            image_path = command[command.index("--params-file") + 1]
            local = install / image_path.removeprefix("/mira/ros2_ws/install/")
            assert local.is_file(), f"{name}: {image_path} is not installed by the workspace"
    dockerfile = (ROOT / "docker/Dockerfile").read_text()
    assert dockerfile.startswith("#") and "FROM ros:jazzy" in dockerfile
    for line in dockerfile.splitlines():
        if line.startswith("COPY "):
            source = line.split()[1]
            assert (ROOT / source).exists(), f"Dockerfile copies {source}, which is not in the repository"


def test_real_cell_compose_launches_an_installed_launch_file():
    compose = yaml.safe_load((ROOT / "docker/compose.real.yaml").read_text())
    (service,) = compose["services"].values()
    command = service["command"]
    assert command[:3] == ["ros2", "launch", "mira_bringup"]
    from ament_index_python.packages import get_package_share_directory

    assert (Path(get_package_share_directory("mira_bringup")) / "launch" / command[3]).is_file()
    assert any(arg.startswith("robot_ip:=") for arg in command)


def test_launch_file_uses_the_same_node_lists():
    source = (ROOT / "ros2_ws/src/mira_bringup/launch/sim_cell.launch.py").read_text()
    tree = ast.parse(source)
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) for alias in node.names}
    assert {"stack_nodes", "Node", "generate_launch_description"} & imported >= {"stack_nodes", "Node"}
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in ast.walk(tree))


def test_stack_with_sets_parameters_on_named_nodes_only():
    specs = stack_with("sim-full", {"policy_node": {"checkpoint": "x.pt"}}, without=("executor_node", "console_node"))
    assert [s.name for s in specs] == ["sim_bridge", "capture_node", "nerf_node", "policy_node", "teach_node"]
    by_name = {s.name: s for s in specs}
    assert by_name["policy_node"].parameters == {"checkpoint": "x.pt"}
    assert by_name["nerf_node"].parameters == stack_nodes("sim-full")[2].parameters
    with pytest.raises(ValueError, match="nerf"):
        stack_with("sim", {"nerf_node": {"time_budget_s": 1.0}})


def test_a_node_instance_is_renamed_remapped_and_keeps_the_parameter_files_values():
    (policy,) = [s for s in stack_nodes("sim-full") if s.name == "policy_node"]
    policy = dataclasses.replace(policy, parameters={"checkpoint": "x.pt"})
    instance = node_instance(policy, "policy_node_arm1", {"/mira/query_pick": "/mira/arm1/query_pick"})
    command = instance.command()
    pairs = {(command[i], command[i + 1]) for i in range(len(command) - 1)}
    assert ("-r", "__node:=policy_node_arm1") in pairs and ("-r", "/mira/query_pick:=/mira/arm1/query_pick") in pairs
    # the YAML's section is keyed "policy_node": its values go explicitly, the spec's own on top
    assert ("-p", "grid_k:=11") in pairs and ("-p", "confidence_floor:=0.0") in pairs
    assert ("-p", "checkpoint:='x.pt'") in pairs and instance.name == "policy_node_arm1"
    assert "__node" not in " ".join(policy.command())  # the original keeps its name


def test_make_model_fits_its_demonstrations_as_the_cell_fits():
    from mira_bringup.executables import config_file
    from mira_common.fit_budget import DEFAULT_FIT_ITERATIONS

    cell = yaml.safe_load(Path(config_file("cell.yaml")).read_text())
    assert cell["nerf_node"]["ros__parameters"]["max_iterations"] == DEFAULT_FIT_ITERATIONS
    from mira_policy.make_model import build_parser

    assert (
        build_parser().parse_args(["--task", "block-insertion", "--demos", "1"]).fit_iterations
        == DEFAULT_FIT_ITERATIONS
    )
