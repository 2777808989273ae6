"""The shared spin loop keeps a node serving while other threads destroy its entities."""

from __future__ import annotations

import time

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
