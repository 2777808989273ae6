"""Goals sent from outside the spinning thread are answered even when the answer comes at once.

rclpy's ``ActionClient`` registers a goal's future only after the request is out; an executor
thread taking the server's answer in between drops it (ros2/rclpy#1123, seen here as
"/mira/capture did not answer the goal"). The window is widened on purpose by a client handle
that waits after sending, so the race happens every time instead of once in hundreds of goals.
A caller that stops waiting cancels its goal.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Iterator

import pytest
from rclpy.action import ActionClient, ActionServer, CancelResponse, GoalResponse

from mira_common import action_call
from mira_common.action_call import LockedActionClient, run_action
from mira_common.testing import spun_node, start_python_script, wait_for_line
from mira_interfaces.action import Capture

ACTION = "/mira_test/instant_capture"
SEND_TO_REGISTER_S = 0.3  # how long a request stays sent but unregistered


class _SlowToRegister:
    """A client handle that waits between sending a request and returning its sequence number."""

    def __init__(self, handle) -> None:
        self._handle = handle

    def send_goal_request(self, request):
        sequence_number = self._handle.send_goal_request(request)
        time.sleep(SEND_TO_REGISTER_S)
        return sequence_number

    def send_result_request(self, request):
        sequence_number = self._handle.send_result_request(request)
        time.sleep(SEND_TO_REGISTER_S)
        return sequence_number

    def __getattr__(self, name: str):
        return getattr(self._handle, name)


@pytest.fixture(scope="module")
def instant_server() -> Iterator[None]:
    """An action server that accepts and finishes every goal straight away, in a node of its own."""

    def execute(goal_handle):
        goal_handle.succeed()
        result = Capture.Result()
        result.success, result.message = True, "captured nothing"
        return result

    with spun_node("mira_test_action_server") as (server_node, _):
        server = ActionServer(server_node, Capture, ACTION, execute)
        yield
        server.destroy()


def _slowed(client: ActionClient) -> ActionClient:
    assert client.wait_for_server(timeout_sec=15.0)
    time.sleep(action_call.DISCOVERY_SETTLE_S)
    client._client_handle = _SlowToRegister(client._client_handle)
    return client


def test_plain_client_loses_an_answer_that_beats_the_registration(client_node, instant_server):
    """The injected delay reproduces the race (else the test below would prove nothing)."""
    client = _slowed(ActionClient(client_node, Capture, ACTION))
    try:
        sent = client.send_goal_async(Capture.Goal())
        time.sleep(2.0)
        assert not sent.done(), "rclpy's ActionClient guards this race now: LockedActionClient may go"
    finally:
        client.destroy()


def test_locked_client_gets_goal_and_result_answered(client_node, instant_server, monkeypatch):
    client = _slowed(LockedActionClient(client_node, Capture, ACTION))
    monkeypatch.setitem(action_call._clients, client_node, {(Capture, ACTION): client})
    try:
        for _ in range(3):
            outcome = run_action(client_node, Capture, ACTION, Capture.Goal(), timeout_s=10.0, server_timeout_s=5.0)
            assert outcome.accepted
            assert outcome.result.success and outcome.result.message == "captured nothing"
    finally:
        client.destroy()


def test_run_action_uses_the_locked_client(client_node, instant_server):
    try:
        accepted: list = []
        outcome = run_action(client_node, Capture, ACTION, Capture.Goal(), timeout_s=10.0, on_accepted=accepted.append)
        assert outcome.accepted and outcome.result.success
        assert len(accepted) == 1 and accepted[0].accepted  # the handle, for cancelling from elsewhere
        assert isinstance(action_call.action_client(client_node, Capture, ACTION, 5.0), LockedActionClient)
    finally:
        action_call.forget_action_clients()


ENDLESS = "/mira_test/endless_capture"
SLOW_TO_ACCEPT = "/mira_test/slow_to_accept_capture"


def until_cancelled(cancelled: threading.Event):
    """An execute callback that runs until its goal is cancelled (then sets ``cancelled``), 30 s at most."""

    def execute(goal_handle):
        deadline = time.monotonic() + 30.0
        while not goal_handle.is_cancel_requested and time.monotonic() < deadline:
            time.sleep(0.02)
        if goal_handle.is_cancel_requested:
            cancelled.set()
            goal_handle.canceled()
        else:
            goal_handle.abort()
        return Capture.Result()

    return execute


def test_a_caller_that_gives_up_cancels_its_goal(client_node):
    """A goal whose caller stops waiting (its timeout here; Ctrl-C takes the same path) is
    cancelled: a kit cycle must not go on moving the robot after kit_once has gone."""
    cancelled = threading.Event()

    with spun_node("mira_test_endless_server", num_threads=3) as (server_node, _):
        server = ActionServer(
            server_node,
            Capture,
            ENDLESS,
            until_cancelled(cancelled),
            cancel_callback=lambda _handle: CancelResponse.ACCEPT,
        )
        try:
            with pytest.raises(TimeoutError, match="did not finish"):
                run_action(client_node, Capture, ENDLESS, Capture.Goal(), timeout_s=1.0)
            assert cancelled.wait(5.0), "the server never saw a cancel request"
        finally:
            action_call.forget_action_clients()
            server.destroy()


def test_a_goal_accepted_after_its_caller_gave_up_is_cancelled(client_node):
    """The caller stops waiting for the goal's acceptance; the server accepts it a moment later:
    the goal is cancelled then, not left to run."""
    cancelled = threading.Event()

    def slow_to_accept(_goal):
        time.sleep(1.0)
        return GoalResponse.ACCEPT

    with spun_node("mira_test_slow_server", num_threads=3) as (server_node, _):
        server = ActionServer(
            server_node,
            Capture,
            SLOW_TO_ACCEPT,
            until_cancelled(cancelled),
            goal_callback=slow_to_accept,
            cancel_callback=lambda _handle: CancelResponse.ACCEPT,
        )
        try:
            assert action_call.action_client(client_node, Capture, SLOW_TO_ACCEPT, 15.0).wait_for_server(15.0)
            with pytest.raises(TimeoutError, match="did not answer the goal"):
                run_action(client_node, Capture, SLOW_TO_ACCEPT, Capture.Goal(), timeout_s=10.0, server_timeout_s=0.3)
            assert cancelled.wait(5.0), "the goal accepted late was never cancelled"
        finally:
            action_call.forget_action_clients()
            server.destroy()


GONE = "/mira_test/server_that_goes_away"
SERVER_THAT_GOES_AWAY = f"""
import time
import rclpy
from rclpy.action import ActionServer
from rclpy.callback_groups import ReentrantCallbackGroup
from mira_common.node_runner import run_node
from mira_interfaces.action import Capture

def make_node():
    node = rclpy.create_node("server_that_goes_away")
    def execute(goal_handle):  # never ends the goal by itself, as a node that dies mid-goal
        print("executing", flush=True)
        while node.context.ok():
            time.sleep(0.05)
        return Capture.Result()
    node.server = ActionServer(node, Capture, "{GONE}", execute, callback_group=ReentrantCallbackGroup())
    return node

run_node(make_node)
"""


def goal_in_a_thread(client_node) -> tuple[threading.Thread, list[BaseException]]:
    """A caller (not started yet) of a goal of the server that goes away, and what it raised."""
    outcome: list[BaseException] = []

    def call() -> None:
        try:
            run_action(client_node, Capture, GONE, Capture.Goal(), timeout_s=120.0, server_timeout_s=30.0)
        except BaseException as exc:  # the test looks at whatever it was
            outcome.append(exc)

    return threading.Thread(target=call, daemon=True), outcome


def test_a_caller_whose_server_leaves_the_graph_gives_up_within_seconds(client_node):
    """The server's node is stopped mid-goal (kit_once when the executor node was stopped or
    died): the caller says so within seconds instead of waiting out its timeout (30 min for kit_once)."""
    server = start_python_script(SERVER_THAT_GOES_AWAY)
    caller, outcome = goal_in_a_thread(client_node)
    try:
        caller.start()
        wait_for_line(server, "executing")
        stopped_at = time.monotonic()
        server.send_signal(signal.SIGTERM)
        server.wait(timeout=30.0)
        caller.join(timeout=action_call.SERVER_GONE_S + 10.0)
        assert not caller.is_alive(), "the caller still waits for a server that has gone"
        assert outcome and isinstance(outcome[0], action_call.ActionServerGone), outcome
        assert "left the graph" in str(outcome[0]) and "/server_that_goes_away" in str(outcome[0]), outcome[0]
        assert time.monotonic() - stopped_at < 30.0
    finally:
        if server.poll() is None:
            server.kill()
        action_call.forget_action_clients()


def test_a_server_killed_and_started_again_is_not_taken_for_the_one_that_accepted(client_node):
    """The server's node is killed (no goodbye on DDS) and a supervisor starts it again under the
    same name at once, as the stack launcher does: the new server knows nothing of the goal, so
    the caller gives up once the killed one's liveliness lease (the cell's DDS profile) has run
    out, instead of waiting out its timeout."""
    server = start_python_script(SERVER_THAT_GOES_AWAY)
    again = None
    caller, outcome = goal_in_a_thread(client_node)
    try:
        caller.start()
        wait_for_line(server, "executing")
        killed_at = time.monotonic()
        server.kill()
        server.wait(timeout=30.0)
        again = start_python_script(SERVER_THAT_GOES_AWAY)
        caller.join(timeout=20.0)
        assert not caller.is_alive(), "the caller still waits, taking the new server for the one that died"
        assert outcome and isinstance(outcome[0], action_call.ActionServerGone), outcome
        assert "/server_that_goes_away" in str(outcome[0]), outcome[0]
        assert time.monotonic() - killed_at < 12.0, "more than the 4 s lease and the 3 s grace"
    finally:
        for process in (server, again):
            if process is not None and process.poll() is None:
                process.kill()
        action_call.forget_action_clients()


FEEDBACK_STORM = "/mira_test/feedback_storm_capture"


def test_clients_destroyed_while_the_executor_spins_do_not_kill_it(monkeypatch):
    """``forget_action_clients`` while an executor spins the node and the clients' topics are busy
    (a server's feedback): the executor takes nothing from a destroyed client and keeps serving.
    Before, a take from a freed handle raised inside ``spin()`` and every later answer was lost."""
    monkeypatch.setattr(action_call, "DISCOVERY_SETTLE_S", 0.0)
    stop = threading.Event()

    def storm(goal_handle):
        while not stop.is_set():
            goal_handle.publish_feedback(Capture.Feedback())
            time.sleep(0.0005)
        goal_handle.abort()
        return Capture.Result()

    with spun_node("mira_test_feedback_storm", num_threads=4) as (node, spin_thread):
        server = ActionServer(node, Capture, FEEDBACK_STORM, storm)
        storm_client = LockedActionClient(node, Capture, FEEDBACK_STORM)  # destroyed below, spinning
        try:
            assert storm_client.wait_for_server(timeout_sec=10.0)
            storm_client.send_goal_async(Capture.Goal())
            for _ in range(60):
                action_call.action_client(node, Capture, FEEDBACK_STORM, 10.0)
                action_call.forget_action_clients()
                assert spin_thread.is_alive(), "the executor died taking from a destroyed client"
            time.sleep(0.5)  # a take from the last one destroyed
            assert spin_thread.is_alive(), "the executor died taking from a destroyed client"
        finally:
            stop.set()
            action_call.forget_action_clients()
            storm_client.destroy()
            server.destroy()
