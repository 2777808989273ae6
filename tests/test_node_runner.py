"""The shared spin loop keeps a node serving while other threads destroy its entities, and
command-line clients that spin in the background exit cleanly."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

import pytest
from spun_node import spun_node
from std_msgs.msg import String


def test_spin_survives_subscriptions_destroyed_while_it_waits():
    # The capture node opens and closes its camera subscriptions around every capture, from an
    # executor thread; rclpy's own spin() dies of InvalidHandle within a few dozen such cycles.
    with spun_node("spin_survival", num_threads=4) as (node, spinner):
        publisher = node.create_publisher(String, "/spin_survival", 10)
        node.create_timer(0.001, lambda: publisher.publish(String(data="x")))
        received: list[str] = []
        cycles_end = time.monotonic() + 8.0  # plain spin() died within 35 cycles (3 s) in 5 of 5 runs
        for _ in range(150):
            if time.monotonic() > cycles_end:
                break
            sub = node.create_subscription(String, "/spin_survival", lambda m: received.append(m.data), 10)
            time.sleep(0.005)
            node.destroy_subscription(sub)
            assert spinner.is_alive(), "the executor thread died"
        assert received, "no message ever reached a subscription"
        # Still serving: a fresh subscription receives.
        after: list[str] = []
        node.create_subscription(String, "/spin_survival", lambda m: after.append(m.data), 10)
        deadline = time.monotonic() + 5.0
        while not after and time.monotonic() < deadline:
            time.sleep(0.01)
        assert after, "the node stopped delivering messages"
    assert not spinner.is_alive(), "spin did not return on shutdown"


CLIENT_EXITS = {
    # kit_once, collect and oracle_episode: work inside node_in_background, then return
    "node_in_background": """
        import rclpy
        from mira_common.node_runner import node_in_background
        with node_in_background(lambda: rclpy.create_node("exit_check")) as node:
            node.create_publisher(String, "/exit_check", 10).publish(String(data="x"))
    """,
    # a bench's early return that skips spinner.stop()
    "spinner never stopped": """
        import rclpy
        from rclpy.executors import MultiThreadedExecutor
        from mira_common.node_runner import BackgroundSpinner
        rclpy.init()
        executor = MultiThreadedExecutor(num_threads=2)
        executor.add_node(rclpy.create_node("exit_check"))
        BackgroundSpinner(executor)
    """,
}


@pytest.mark.parametrize("case", CLIENT_EXITS)
def test_a_client_spinning_in_the_background_exits_with_its_own_code(case):
    # A daemon spin thread still inside rclpy's wait at interpreter exit aborted the process
    # ("terminate called without an active exception", exit -6): kit_once reported a
    # failed cycle as a crash. It did so on every one of 20 runs of the first case.
    script = "from std_msgs.msg import String\n" + textwrap.dedent(CLIENT_EXITS[case]) + "raise SystemExit(3)\n"
    for _ in range(3):
        run = subprocess.run(
            [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, env=os.environ.copy()
        )
        assert run.returncode == 3, f"exit {run.returncode}: {run.stderr[-500:]}"
        assert "terminate called" not in run.stderr
