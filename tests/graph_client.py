"""Small blocking helpers for tests that talk to node processes from the test process."""

from __future__ import annotations

import os
import threading
import time
import weakref
from collections.abc import Callable

import pytest
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from mira_bringup.processes import NodeSpec, ProcessGroup
from mira_common.action_call import forget_action_clients
from mira_common.service_call import ServiceError, call_service, forget_service_clients, service_client

# Groups started by start_graph and not yet collected: a failed call shows what their nodes said.
_live_groups: weakref.WeakSet[ProcessGroup] = weakref.WeakSet()


class TopicRecorder:
    """Keeps every message of one topic (thread-safe) while it exists."""

    def __init__(self, node: Node, msg_type: type, topic: str, depth: int = 50) -> None:
        self.node = node
        self.messages: list = []
        self.times: list[float] = []
        self._lock = threading.Lock()
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self.sub = node.create_subscription(msg_type, topic, self._on, qos)

    def _on(self, msg) -> None:
        with self._lock:
            self.messages.append(msg)
            self.times.append(time.monotonic())

    def snapshot(self) -> list:
        with self._lock:
            return list(self.messages)

    def wait_for(self, predicate: Callable[[list], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate(self.snapshot()):
                return True
            time.sleep(0.02)
        return predicate(self.snapshot())

    def close(self) -> None:
        self.node.destroy_subscription(self.sub)


def call(node: Node, srv_type: type, name: str, request=None, timeout_s: float = 10.0):
    try:
        client = service_client(node, srv_type, name)
        return call_service(client, request if request is not None else srv_type.Request(), timeout_s, 15.0)
    except ServiceError as exc:
        raise ServiceError(f"{exc}\n{graph_output_tails()}") from exc


def graph_output_tails(chars: int = 1500) -> str:
    """The last output of every node of the live groups, for a failure message."""
    tails = []
    for group in list(_live_groups):
        for name, process in group.nodes.items():
            state = "running" if process.running() else f"exited {process.process.poll()}"
            tails.append(f"--- {name} ({state}):\n{process.output[-chars:]}")
    return "\n".join(tails)


def start_graph(specs: list[NodeSpec], env: dict[str, str] | None = None) -> ProcessGroup:
    """Start node processes and wait until each serves; a node that does not fails the test."""
    # Clients of earlier tests' servers would skip the discovery settle and lose a first answer.
    forget_service_clients()
    forget_action_clients()
    # MIRA_TEST_ECHO=1 streams every node's output to the test's stderr (for debugging a graph test).
    group = ProcessGroup(specs, env=env, echo=os.environ.get("MIRA_TEST_ECHO") == "1").start()
    _live_groups.add(group)
    try:
        group.wait_ready()
    except RuntimeError as exc:
        group.stop()
        pytest.fail(str(exc))
    return group
