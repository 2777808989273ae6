"""A subscription that exists only while someone needs its messages.

A Python subscriber to a 100 Hz topic costs 10-40 % of a core on these machines (rclpy's
executor wakes and dispatches for every message), which idle nodes took from the NeRF's fits
and renders. Clients of the cell's state topics (``ArmClient``: ``/joint_states``,
``SuctionClient``: ``/mira/suction/grasped``) therefore hold their subscription inside
``with sub.held():`` blocks around the motion that needs it. Blocks nest and may come from
several threads; the last one to leave destroys the subscription, which is safe while the
executor spins (``mira_common.node_runner.spin_until_shutdown``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile


class OnDemandSubscription:
    def __init__(
        self,
        node: Node,
        msg_type: Any,
        topic: str,
        callback: Callable[[Any], None],
        qos: QoSProfile | int,
        callback_group: CallbackGroup | None = None,
        on_demand: bool = True,
    ) -> None:
        self.node = node
        self.topic = topic
        self.on_demand = on_demand
        self._args = (msg_type, topic, callback, qos)
        self._callback_group = callback_group
        self._subscription = None
        self._holders = 0
        self._lock = threading.Lock()
        if not on_demand:
            self._subscribe()

    def _subscribe(self) -> None:
        self._subscription = self.node.create_subscription(*self._args, callback_group=self._callback_group)

    @property
    def active(self) -> bool:
        with self._lock:
            return self._subscription is not None

    @contextmanager
    def held(self) -> Iterator[float | None]:
        """Hold the subscription for the block. Yields the local monotonic time at which this block
        created it (its first message is still to come), or None if it already existed."""
        if not self.on_demand:
            yield None
            return
        with self._lock:
            self._holders += 1
            opened_at = None
            if self._subscription is None:
                opened_at = time.monotonic()
                self._subscribe()
        try:
            yield opened_at
        finally:
            with self._lock:
                self._holders -= 1
                if self._holders == 0 and self._subscription is not None:
                    self.node.destroy_subscription(self._subscription)
                    self._subscription = None
