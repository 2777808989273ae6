"""Send an action goal and wait for its result, from a thread outside the node's executor.

Clients are made once per node and action and kept: a client made just before its first
goal can be matched by the server's request reader before the server has discovered its
result reader (Fast DDS), and then the answer is lost. A new client also waits a moment
after discovery for the same reason.

Goals are sent from a thread other than the one spinning the node, which rclpy 7.1's
``ActionClient`` does not guard (ros2/rclpy#1123): the executor can take the server's answer
between the request going out and its future being registered, logs "Ignoring unexpected goal
response" and the future never completes. ``LockedActionClient`` closes that window.
"""

from __future__ import annotations

import threading
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field

from rclpy.action import ActionClient
from rclpy.node import Node


@dataclass
class ActionOutcome:
    accepted: bool
    status: int  # action_msgs/GoalStatus
    result: object | None
    feedback: list = field(default_factory=list)


class LockedActionClient(ActionClient):
    """An ``ActionClient`` whose requests are registered before the executor may take their answers.

    Sending a request and registering its future happen under one lock, and the executor takes
    answers (``take_data``) under the same lock; an answer that arrives in between waits for the
    registration instead of being dropped. (Service clients already do this in rclpy.)
    """

    def __init__(self, *args, **kwargs) -> None:
        # Before the base class's __init__: it adds the client to the node, where a spinning
        # executor may use it at once.
        self._request_lock = threading.RLock()
        self._destroyed = False
        super().__init__(*args, **kwargs)

    def send_goal_async(self, goal, feedback_callback=None, goal_uuid=None):
        with self._request_lock:
            return super().send_goal_async(goal, feedback_callback=feedback_callback, goal_uuid=goal_uuid)

    def _cancel_goal_async(self, goal_handle):
        with self._request_lock:
            return super()._cancel_goal_async(goal_handle)

    def _get_result_async(self, goal_handle):
        with self._request_lock:
            return super()._get_result_async(goal_handle)

    # An executor spinning in another thread can still hold this client in the list of waitables
    # it took before ``destroy``: rclpy 7.1's ``destroy`` frees the handle first and removes the
    # waitable after, and the executor adds a waitable it could not enter to its wait set anyway
    # and takes from it later: ``RCLError`` inside ``spin()``, which kills the executor (every
    # later answer to that node is lost). Once destroyed (flagged before the handle is freed),
    # the client adds, reports and takes nothing.
    def add_to_wait_set(self, wait_set) -> None:
        with self._request_lock:
            if not self._destroyed:
                super().add_to_wait_set(wait_set)

    def is_ready(self, wait_set):
        with self._request_lock:
            return False if self._destroyed else super().is_ready(wait_set)

    def take_data(self):
        with self._request_lock:
            return {} if self._destroyed else super().take_data()

    def destroy(self) -> None:
        with self._request_lock:
            if self._destroyed:
                return
            self._destroyed = True
            super().destroy()


# After the server is discovered, let discovery finish the other way before the first goal.
DISCOVERY_SETTLE_S = 0.5
_clients: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_clients_lock = threading.Lock()


def action_client(node: Node, action_type: type, name: str, server_timeout_s: float) -> LockedActionClient:
    """The node's client for this action, made (and its server awaited) on first use."""
    with _clients_lock:
        per_node = _clients.setdefault(node, {})
        client = per_node.get((action_type, name))
        fresh = client is None
        if fresh:
            client = per_node[(action_type, name)] = LockedActionClient(node, action_type, name)
    if not client.wait_for_server(timeout_sec=server_timeout_s):
        raise ActionServerUnavailable(f"action server {name} is not available")
    if fresh:
        time.sleep(DISCOVERY_SETTLE_S)
    return client


def forget_action_clients() -> None:
    """Destroy every cached client (after servers were restarted: a cached client skips the
    settle, and a new server may not have matched its readers yet)."""
    with _clients_lock:
        cached = [client for per_node in _clients.values() for client in per_node.values()]
        _clients.clear()
    for client in cached:
        client.destroy()


CANCEL_ANSWER_S = 2.0  # how long a caller that gives up waits for the server to accept the cancel
# How long the action server may be missing from the graph during a goal before the caller
# gives up on its result (the server's process died or was stopped: no result will come).
SERVER_GONE_S = 3.0


class ActionServerGone(TimeoutError):
    """The action server left the graph while its goal ran: its result will never come."""


class ActionServerUnavailable(TimeoutError):
    """No server of the action came onto the graph in time (never started, stopped or died)."""


def action_server_node(node: Node, name: str) -> str:
    """The fully qualified name of the node serving action ``name`` ('' when none is on the graph):
    what a message names when that server goes away (the action's name alone points at no process)."""
    send_goal = f"{name}/_action/send_goal"
    for node_name, namespace in node.get_node_names_and_namespaces():
        try:
            services = node.get_service_names_and_types_by_node(node_name, namespace)
        except Exception:  # the node left between the two graph queries
            continue
        if any(service == send_goal for service, _ in services):
            return f"{namespace.rstrip('/')}/{node_name}"
    return ""


def status_publisher_gids(node: Node, name: str) -> frozenset[bytes]:
    """The endpoints publishing action ``name``'s goal status: one server instance's identity. A
    server started again under the same name (a respawned node) has new ones, and knows nothing
    of the goals the old one had accepted."""
    try:
        infos = node.get_publishers_info_by_topic(f"{name}/_action/status")
    except Exception:  # the graph changed under the query
        return frozenset()
    return frozenset(bytes(info.endpoint_gid) for info in infos)


def run_action(
    node: Node,
    action_type: type,
    name: str,
    goal: object,
    timeout_s: float,
    on_feedback: Callable[[object, object], None] | None = None,
    server_timeout_s: float = 15.0,
    on_accepted: Callable[[object], None] | None = None,
) -> ActionOutcome:
    """``on_feedback(feedback, goal_handle)`` runs for every feedback message (it may cancel);
    ``on_accepted(goal_handle)`` once the server has accepted the goal (to cancel it from elsewhere).

    If the result does not come within ``timeout_s`` (``TimeoutError``) or the caller is
    interrupted (``KeyboardInterrupt``), the goal is cancelled before the exception goes on.
    If the server that accepted the goal leaves the graph for ``SERVER_GONE_S`` while the goal
    runs, ``ActionServerGone``, also when a new server of the same name has come up meanwhile.
    """
    client = action_client(node, action_type, name, server_timeout_s)
    outcome = ActionOutcome(False, 0, None)
    handle_box: list = []

    def keep(msg) -> None:
        outcome.feedback.append(msg.feedback)
        if on_feedback is not None and handle_box:
            on_feedback(msg.feedback, handle_box[0])

    send = client.send_goal_async(goal, feedback_callback=keep)
    gave_up = threading.Event()

    def cancel_if_given_up(future) -> None:  # a goal accepted after the caller stopped waiting
        if not gave_up.is_set() or future.cancelled() or future.exception() is not None:
            return
        handle = future.result()
        if handle is not None and handle.accepted:
            handle.cancel_goal_async()

    send.add_done_callback(cancel_if_given_up)
    result = None
    try:
        _wait(node, send, server_timeout_s, f"{name} did not answer the goal")
        handle = send.result()
        if not handle.accepted:
            return outcome
        outcome.accepted = True
        server_node = action_server_node(node, name)
        accepted_by = status_publisher_gids(node, name)
        handle_box.append(handle)
        if on_accepted is not None:
            on_accepted(handle)
        result = handle.get_result_async()
        gone = f"{name} left the graph before answering: " + (
            f"its node {server_node} stopped or died" if server_node else "its node stopped or died"
        )

        def server_present() -> bool:
            if not accepted_by:  # identity unknown: any server of the name will do
                return client.server_is_ready()
            return bool(accepted_by & status_publisher_gids(node, name))

        _wait(node, result, timeout_s, f"{name} did not finish within {timeout_s:.0f} s", (server_present, gone))
    except ActionServerGone:
        raise  # nobody left to cancel
    except (TimeoutError, KeyboardInterrupt):
        # A caller that gives up (its timeout, Ctrl-C, SIGTERM) stops the goal: a kit cycle left
        # running would move the robot with nobody watching.
        gave_up.set()
        if node.context.ok():
            try:  # the goal's answer may be on its way: cancel it if it is accepted
                _wait(node, send, CANCEL_ANSWER_S, "")
            except TimeoutError:
                pass  # cancel_if_given_up cancels it when (if) it is accepted
            else:
                if send.result().accepted and (result is None or not result.done()):
                    _cancel(node, name, send.result())
        raise
    outcome.status = result.result().status
    outcome.result = result.result().result
    return outcome


def _cancel(node: Node, name: str, handle) -> None:
    """Ask the server to cancel ``handle``'s goal; say so in the log if it did not agree in time."""
    answer = handle.cancel_goal_async()
    try:
        _wait(node, answer, CANCEL_ANSWER_S, "")
    except TimeoutError:
        node.get_logger().warning(f"{name}: no answer to the cancel request within {CANCEL_ANSWER_S:.0f} s")
        return
    if not answer.result().goals_canceling:
        node.get_logger().warning(f"{name}: the server is not cancelling the goal (it may have just ended)")


def _wait(
    node: Node, future, timeout_s: float, message: str, server: tuple[Callable[[], bool], str] | None = None
) -> None:
    """Until ``future`` is done; ``TimeoutError`` after ``timeout_s`` or on shutdown, and
    ``ActionServerGone`` (with ``server``'s message) once ``server`` (is-present check, message)
    has said the server is missing for ``SERVER_GONE_S``."""
    deadline = time.monotonic() + timeout_s
    next_server_check = time.monotonic()
    server_seen = time.monotonic()
    while not future.done():
        now = time.monotonic()
        if now > deadline:
            raise TimeoutError(message)
        if not node.context.ok():  # shut down under us: no answer can arrive any more
            raise TimeoutError(f"{message or 'no answer'}: the node is shutting down")
        if server is not None and now >= next_server_check:  # a graph query: not every 10 ms
            next_server_check = now + 0.25
            if server[0]():
                server_seen = now
            elif now - server_seen > SERVER_GONE_S and not future.done():
                raise ActionServerGone(server[1])
        time.sleep(0.01)
