"""The project's executor keeps a 100 Hz ``/joint_states`` subscriber fed at a tenth of a core,
where rclpy 7.1's ``MultiThreadedExecutor`` spins a thread flat out and loses whole seconds of
states; and it runs callbacks as a multi-threaded executor must."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import pytest
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.context import Context
from rclpy.executors import Executor, MultiThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from mira_common.arm_client import ArmClient
from mira_common.pooled_executor import PooledExecutor
from mira_common.testing import start_python_script, wait_for_line

STATE_PUBLISHER = """
    import time, rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool
    from mira_common.ur5 import UR5_JOINT_NAMES
    rclpy.init()
    node = rclpy.create_node("joint_states_100hz")
    publisher = node.create_publisher(JointState, "/joint_states", 10)
    grasped = node.create_publisher(Bool, "/mira/suction/grasped", 10)
    print("ready", flush=True)
    next_s = time.monotonic()
    while True:
        msg = JointState(name=list(UR5_JOINT_NAMES), position=[0.0] * 6, velocity=[0.0] * 6)
        msg.header.stamp = node.get_clock().now().to_msg()
        publisher.publish(msg)
        grasped.publish(Bool(data=False))
        next_s += 0.01
        time.sleep(max(0.0, next_s - time.monotonic()))
"""


def thread_cpu_s(native_id: int) -> float:
    fields = open(f"/proc/self/task/{native_id}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@contextmanager
def spinning(make_executor: Callable[[Context], Executor], name: str) -> Iterator[tuple[Node, dict]]:
    """A node of its own context on ``make_executor``'s executor, spun by a thread whose native id is in the dict."""
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node(name, context=context)
    executor = make_executor(context)
    executor.add_node(node)
    info: dict = {}

    def spin() -> None:
        info["native_id"] = threading.get_native_id()
        executor.spin()

    thread = threading.Thread(target=spin, name=f"spin-{name}")
    thread.start()
    try:
        yield node, info
    finally:
        executor.shutdown(timeout_sec=2.0)
        thread.join(5.0)
        node.destroy_node()
        rclpy.shutdown(context=context)


@pytest.fixture(scope="module")
def joint_states_100hz() -> Iterator[None]:
    process = start_python_script(STATE_PUBLISHER)
    try:
        wait_for_line(process, "ready")
        yield
    finally:
        process.kill()
        process.wait(10)


def measure_states(make_executor: Callable[[Context], Executor], window_s: float = 5.0) -> tuple[float, int, float]:
    """(spinning thread's share of a core, states received, longest gap in s) for an ``ArmClient`` over ``window_s``,
    in a node that also takes the 100 Hz grasp signal and runs a 10 Hz timer, as the executor's does."""
    arrivals: list[float] = []

    class RecordingArm(ArmClient):
        def _on_joint_state(self, msg) -> None:
            arrivals.append(time.monotonic())
            super()._on_joint_state(msg)

    with spinning(make_executor, "state_reader") as (node, info):
        RecordingArm(node)
        node.create_subscription(Bool, "/mira/suction/grasped", lambda msg: None, 10)
        node.create_timer(0.1, lambda: None)
        deadline = time.monotonic() + 10.0
        while len(arrivals) < 20 and time.monotonic() < deadline:  # matched and flowing
            time.sleep(0.05)
        cpu0, t0, n0 = thread_cpu_s(info["native_id"]), time.monotonic(), len(arrivals)
        time.sleep(window_s)
        cpu1, t1 = thread_cpu_s(info["native_id"]), time.monotonic()
        window = [t for t in arrivals[n0:] if t <= t1]
    gaps = [b - a for a, b in zip([t0, *window], [*window, t1])]
    return (cpu1 - cpu0) / (t1 - t0), len(window), max(gaps)


def test_rclpy_multithreaded_executor_starves_a_100hz_subscriber(joint_states_100hz):
    # The fault itself (ros2/rclpy#1452) on the rclpy of this environment. If this stops failing,
    # rclpy was fixed (ros2/rclpy#1547) and PooledExecutor can go.
    # The fault comes in bursts: some 5 s windows are clean (22 % of a core, 23 ms gaps seen in CI), so
    # up to five windows are tried, and a clean result from all five means rclpy changed.
    windows = []
    for _ in range(5):
        cpu, received, gap_s = measure_states(lambda context: MultiThreadedExecutor(num_threads=4, context=context))
        windows.append(f"{cpu:.0%} of a core, {received} states, longest gap {gap_s:.3f} s")
        print(f"MultiThreadedExecutor, 5 s: {windows[-1]}")
        if cpu > 0.5 or gap_s > 0.1:
            return
    pytest.fail(
        f"rclpy's MultiThreadedExecutor no longer spins hot in 5 windows ({'; '.join(windows)}): is rclpy fixed?"
    )


def test_pooled_executor_keeps_a_100hz_subscriber_fed(joint_states_100hz):
    cpu, received, gap_s = measure_states(lambda context: PooledExecutor(4, context=context))
    print(f"PooledExecutor: spin thread {cpu:.0%} of a core, {received} states in 5 s, longest gap {gap_s:.3f} s")
    assert received >= 450, f"{received} of about 500 states arrived"
    assert gap_s < 0.1, f"a {gap_s:.3f} s gap between states"
    assert cpu < 0.3, f"the spinning thread used {cpu:.0%} of a core"


def test_a_task_waiting_for_a_worker_is_handed_over_once():
    # Every worker blocked: rclpy 7.1 hands the waiting timer task over again in a loop.
    submitted: list[object] = []

    class CountingPooledExecutor(PooledExecutor):
        def _run(self, task) -> None:
            submitted.append(task)
            super()._run(task)

    release = threading.Event()
    ticks: list[float] = []
    with spinning(lambda context: CountingPooledExecutor(2, context=context), "blocked") as (node, info):
        group = ReentrantCallbackGroup()
        node.create_timer(0.01, lambda: release.wait(3.0), callback_group=group)  # takes both workers
        time.sleep(0.3)
        node.create_timer(0.01, lambda: ticks.append(time.monotonic()), callback_group=MutuallyExclusiveCallbackGroup())
        time.sleep(0.3)
        cpu0, t0 = thread_cpu_s(info["native_id"]), time.monotonic()
        time.sleep(1.0)
        share = (thread_cpu_s(info["native_id"]) - cpu0) / (time.monotonic() - t0)
        handed = len(submitted)
        release.set()
        time.sleep(0.5)
    assert not ticks or ticks[0] > t0 + 1.0, "a callback ran while both workers were blocked"
    assert handed <= 3, f"{handed} tasks reached the workers while both were blocked"
    assert share < 0.2, f"the spinning thread used {share:.0%} of a core waiting for a worker"
    assert ticks, "the waiting callback never ran once a worker was free"


def test_callbacks_run_in_parallel_and_a_service_can_call_a_service():
    with spinning(lambda context: PooledExecutor(4, context=context), "pooled_services") as (node, _):
        inner_group, outer_group = MutuallyExclusiveCallbackGroup(), MutuallyExclusiveCallbackGroup()
        node.create_service(
            Trigger,
            "/pooled/inner",
            lambda _req, res: Trigger.Response(success=True, message="inner"),
            callback_group=inner_group,
        )
        client = node.create_client(Trigger, "/pooled/inner", callback_group=inner_group)

        def outer(_request, response):
            future = client.call_async(Trigger.Request())
            deadline = time.monotonic() + 5.0
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.01)
            response.success = future.done() and future.result().success
            response.message = future.result().message if future.done() else "inner call timed out"
            return response

        node.create_service(Trigger, "/pooled/outer", outer, callback_group=outer_group)
        caller = node.create_client(Trigger, "/pooled/outer", callback_group=ReentrantCallbackGroup())
        assert caller.wait_for_service(5.0)
        answer = caller.call(Trigger.Request(), timeout_sec=10.0)
        assert answer is not None and answer.success and answer.message == "inner"

        started: list[float] = []
        both = threading.Barrier(2, timeout=3.0)

        def meet() -> None:
            started.append(time.monotonic())
            both.wait()  # only returns when two callbacks run at once

        group = ReentrantCallbackGroup()
        timers = [node.create_timer(0.05, meet, callback_group=group) for _ in range(2)]
        time.sleep(0.5)
        for timer in timers:
            timer.cancel()
        assert not both.broken, "two callbacks of a reentrant group never ran at the same time"


def test_a_callback_exception_ends_spin():
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("pooled_raises", context=context)
    executor = PooledExecutor(2, context=context)
    executor.add_node(node)

    def fail() -> None:
        raise RuntimeError("callback failed")

    node.create_timer(0.05, fail)
    errors: list[BaseException] = []

    def spin() -> None:
        try:
            executor.spin()
        except RuntimeError as exc:
            errors.append(exc)

    thread = threading.Thread(target=spin)
    thread.start()
    thread.join(5.0)
    try:
        assert not thread.is_alive(), "spin() went on after a callback raised"
        assert errors and str(errors[0]) == "callback failed"
    finally:
        executor.shutdown(timeout_sec=1.0)
        thread.join(5.0)
        node.destroy_node()
        rclpy.shutdown(context=context)
