"""The shared spin loop keeps a node serving while other threads destroy its entities, a node
stops cleanly on SIGINT and SIGTERM, and command-line clients that spin in the background exit
cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from std_msgs.msg import String

from mira_common.testing import spun_node, start_python_script, wait_for_line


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
        from mira_common.node_runner import BackgroundSpinner
        from mira_common.pooled_executor import PooledExecutor
        rclpy.init()
        executor = PooledExecutor(2)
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


def idle_node(close: str = 'print("closed", flush=True)') -> str:
    """A node as every MIRA node runs (run_node), idle after one timer callback has said it
    spins; its ``close()`` runs the statements ``close``."""
    return f"""
    import time
    import rclpy
    from mira_common.node_runner import run_node

    def make_node():
        node = rclpy.create_node("stop_check")
        def spinning():
            timer.cancel()
            print("spinning", flush=True)
        timer = node.create_timer(0.05, spinning)
        def close():
            {close}
        node.close = close
        return node

    run_node(make_node)
"""


def _stop(process: subprocess.Popen, sig: int, within_s: float) -> tuple[int | None, str]:
    """Send ``sig``; (exit code or None if it is still running after ``within_s``, its output)."""
    process.send_signal(sig)
    try:
        output, _ = process.communicate(timeout=within_s)
        return process.returncode, output
    except subprocess.TimeoutExpired:
        process.kill()
        return None, process.communicate()[0]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_spinning_node_stops_cleanly_on_every_signal(sig):
    # Under rclpy's handlers 8 of 40 SIGINTs left the process waiting at exit for a thread-pool
    # worker, and 16 of 77 SIGTERMs ended in an RCLError traceback or a wait nothing woke.
    # Ten attempts: the old loop failed one in five, so it passed all ten about one time in ten.
    for attempt in range(10):
        process = start_python_script(idle_node())
        wait_for_line(process, "spinning")
        code, output = _stop(process, sig, within_s=10.0)
        assert code == 0, f"attempt {attempt}: exit {code}\n{output[-1500:]}"
        assert "Traceback" not in output and "closed" in output, output[-1500:]


def test_a_node_whose_callback_fails_exits_with_an_error():
    # The executor runs in a thread of its own: its death must still end the node with code 1.
    process = start_python_script(
        """
        import rclpy
        from mira_common.node_runner import run_node

        def make_node():
            node = rclpy.create_node("crash_check")
            def crash():
                raise RuntimeError("callback failed")
            node.create_timer(0.05, crash)
            return node

        run_node(make_node)
        """
    )
    try:
        output, _ = process.communicate(timeout=20.0)
    except subprocess.TimeoutExpired:
        process.kill()
        pytest.fail(f"the node kept running after its callback failed: {process.communicate()[0][-1500:]}")
    assert process.returncode == 1 and "callback failed" in output, f"exit {process.returncode}\n{output[-1500:]}"


def test_a_second_signal_ends_a_node_whose_shutdown_hangs():
    # A node stuck in its cleanup is ended by the second Ctrl-C (exit 130), as ProcessGroup sends it.
    process = start_python_script(idle_node(close='print("closing", flush=True); time.sleep(60)'))
    try:
        wait_for_line(process, "spinning")
        process.send_signal(signal.SIGINT)
        wait_for_line(process, "closing")
        code, output = _stop(process, signal.SIGINT, within_s=10.0)
    finally:
        if process.poll() is None:
            process.kill()
    assert code == 130, f"exit {code}\n{output[-1500:]}"


def test_a_signal_during_a_slow_start_stops_the_node_at_once():
    # A node still loading (a checkpoint, a scene) is stopped without waiting for it to finish.
    process = start_python_script(
        """
        import time
        import rclpy
        from mira_common.node_runner import run_node

        def make_node():
            print("starting", flush=True)
            time.sleep(60)
            return rclpy.create_node("slow_start")

        run_node(make_node)
        """
    )
    wait_for_line(process, "starting")
    code, output = _stop(process, signal.SIGTERM, within_s=10.0)
    assert code == 0 and "Traceback" not in output, f"exit {code}\n{output[-1500:]}"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_client_is_interrupted_in_its_own_thread_on_every_signal(sig):
    # collect_demos stops on KeyboardInterrupt with code 130; under rclpy's handlers a SIGTERM
    # shut the context down under it and its next publish died of RCLError (6 of 6).
    process = start_python_script(
        """
        import sys, time
        import rclpy
        from std_msgs.msg import String
        from mira_common.node_runner import node_in_background
        try:
            with node_in_background(lambda: rclpy.create_node("interrupt_check")) as node:
                publisher = node.create_publisher(String, "/interrupt_check", 10)
                print("working", flush=True)
                while True:
                    publisher.publish(String(data="x"))
                    time.sleep(0.01)
        except KeyboardInterrupt:
            sys.exit(130)
        """
    )
    wait_for_line(process, "working")
    time.sleep(0.3)
    code, output = _stop(process, sig, within_s=10.0)
    assert code == 130 and "Traceback" not in output, f"exit {code}\n{output[-1500:]}"
