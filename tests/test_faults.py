"""A node of the running cell dies mid-cycle, as a new user would see it: the whole cell up with
``ros2 run mira_bringup stack sim-full``, ``kit_once`` fitting, ``kill -9`` of the NeRF node.

The cycle ends with a message naming the node that went and a plumbing reason, no other node
dies or is stopped, the stack starts the dead node again, and the next cycle runs to its end
without anything else restarted.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import rclpy
import yaml
from rclpy.context import Context

from mira_bringup.executables import config_file, resolve_executable
from mira_common.action_call import forget_action_clients, run_action
from mira_common.cycle_failure import is_plumbing
from mira_common.node_runner import BackgroundSpinner
from mira_common.service_call import call_service, create_client
from mira_interfaces.action import Kit
from mira_interfaces.srv import ResetTask

pytestmark = pytest.mark.graph
NODES = ("sim_bridge", "capture_node", "nerf_node", "policy_node", "executor_node", "console_node")


def node_pids(domain: str) -> dict[str, int]:
    """The stack's node processes on ``domain`` (this test's marker in their environment)."""
    pids: dict[str, int] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            env = (entry / "environ").read_bytes().split(b"\0")
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if f"ROS_DOMAIN_ID={domain}".encode() not in env or b"MIRA_FAULT_TEST=1" not in env:
            continue
        args = [arg.decode(errors="replace") for arg in cmdline.split(b"\0")[:2]]
        for name in NODES:
            if any(arg.endswith(f"/{name}") for arg in args):
                pids[name] = int(entry.name)
    return pids


class Lines:
    """A process's merged output, read by a thread (so its pipe never fills)."""

    def __init__(self, process: subprocess.Popen) -> None:
        self.lines: list[str] = []
        self.thread = threading.Thread(target=self._read, args=(process,), daemon=True)
        self.thread.start()

    def _read(self, process: subprocess.Popen) -> None:
        for line in process.stdout:
            self.lines.append(line)

    def wait_for(self, pattern: str, timeout_s: float, start: int = 0) -> int:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for i, line in enumerate(self.lines[start:], start):
                if re.search(pattern, line):
                    return i
            time.sleep(0.1)
        raise AssertionError(f"no {pattern!r} within {timeout_s:.0f} s:\n" + "".join(self.lines[-60:]))


def cell_yaml_with_a_free_console_port(tmp_path: Path) -> Path:
    """The shipped cell.yaml, the console on a port of its own (8080 may be taken on this machine)."""
    params = yaml.safe_load(config_file("cell.yaml").read_text())
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        params["console_node"]["ros__parameters"]["port"] = s.getsockname()[1]
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(params))
    return path


def test_killing_the_nerf_node_mid_fit_names_it_and_the_cell_recovers_by_itself(tmp_path):
    domain = str(int(os.environ["ROS_DOMAIN_ID"]) + 71)
    env = {**os.environ, "ROS_DOMAIN_ID": domain, "MIRA_FAULT_TEST": "1"}
    params = cell_yaml_with_a_free_console_port(tmp_path)
    stack = subprocess.Popen(
        [str(resolve_executable("mira_bringup", "stack")), "sim-full", "--params-file", str(params)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    out = Lines(stack)
    kit_once = None
    context = Context()
    try:
        ready_lines = ("sim cell", "capture node", "nerf node", "policy node", "executor", "console")
        for ready in ready_lines:
            out.wait_for(f"{ready} ready", 120)
        before = node_pids(domain)
        assert set(before) == set(NODES), before
        kit_once = subprocess.Popen(
            [str(resolve_executable("mira_executor", "kit_once"))],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        said = Lines(kit_once)
        said.wait_for(r"\[kit\] fitting", 180)
        time.sleep(3.0)  # well into the fit
        killed_at = time.monotonic()
        os.kill(before["nerf_node"], signal.SIGKILL)
        kit_once.wait(timeout=60)
        said.thread.join(timeout=5)
        noticed_s = time.monotonic() - killed_at
        told = "".join(said.lines)
        assert kit_once.returncode == 1, told
        assert "FAILURE" in told and "fitting" in told and "/nerf_node" in told and "[node_left]" in told, told
        assert noticed_s < 15.0, f"took {noticed_s:.1f} s to notice"

        out.wait_for(r"nerf_node exited \(code -9\); starting it again", 30)
        restarted_from = out.wait_for(r"nerf_node exited", 1)
        out.wait_for("nerf node ready", 120, start=restarted_from)
        after = node_pids(domain)
        assert stack.poll() is None, "the stack stopped"
        for name in NODES:
            if name != "nerf_node":
                assert after.get(name) == before[name], f"{name} was restarted or died: {before} -> {after}"
        assert after.get("nerf_node") not in (None, before["nerf_node"])

        # The next cycle, with nothing else restarted: a short fit, every stage run by the graph to
        # its end. Whether a 60-iteration fit seats the part is the method's business, not this test's.
        rclpy.init(context=context, domain_id=int(domain))
        node = rclpy.create_node("fault_test_client", context=context)
        spinner = BackgroundSpinner.for_node(node, 2, context)
        try:
            reset = create_client(node, ResetTask, "/mira_sim/reset_task")
            request = ResetTask.Request(task="block-insertion", seed=3, distribution="in-distribution")
            assert call_service(reset, request, 30.0, wait_for_service_s=30.0).success
            outcome = run_action(node, Kit, "/mira/kit", Kit.Goal(fit_max_iterations=60), 600.0)
            result = outcome.result
            assert result is not None and result.fit_iterations == 60, result
            assert "placing" in {fb.stage for fb in outcome.feedback}, result  # the pick was answered
            assert result.success or not is_plumbing(result.failure_reason), result
        finally:
            forget_action_clients()
            spinner.stop()
            node.destroy_node()
            rclpy.shutdown(context=context)
        assert node_pids(domain) == after, "a node died or was restarted during the next cycle"
    finally:
        if kit_once is not None and kit_once.poll() is None:
            kit_once.kill()
        if stack.poll() is None:
            stack.send_signal(signal.SIGINT)
            try:
                stack.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(stack.pid, signal.SIGKILL)


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
