"""A node whose subscriptions are sampled at a fixed rate instead of taken message by message.

The cell's streams are fast (``/joint_states`` and the grasp signal at 100 Hz in the sim cell,
500 Hz from a real UR driver), and rclpy spends most of its time per message in the executor's
wait-set walk, not in the callback: a process taking every message pays that for pages that
show the state five times a second. A ``StreamSampler`` node
keeps only the newest message of each subscription (give them depth-1 QoS) and runs their
callbacks ``rate_hz`` times a second from a thread of its own.
"""

from __future__ import annotations

import threading

from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node


class StreamSampler:
    """``node``: a node for the sampled subscriptions (no parameter services); ``stop()`` ends it."""

    def __init__(self, name: str, rate_hz: float = 10.0, context: Context | None = None) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.node = Node(name, context=context, start_parameter_services=False)
        self.period_s = 1.0 / rate_hz
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, name=f"{name}-sampler", daemon=True)
        self._thread.start()

    def _sample(self) -> None:
        while not self._stop.wait(self.period_s):
            # One spin per ready subscription (a timeout of 0 returns at once when none is ready).
            for _ in range(sum(1 for _ in self.node.subscriptions) + 1):
                self._executor.spin_once(timeout_sec=0.0)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self._executor.shutdown()
        self.node.destroy_node()
