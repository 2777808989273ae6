"""Clients of the cell's 100 Hz state topics hold their subscription only while they need it."""

from __future__ import annotations

import time

from std_msgs.msg import Bool

from mira_common.on_demand_subscription import OnDemandSubscription
from mira_common.testing import spun_node
from mira_executor.primitive_runner import SuctionClient

TOPIC = "/mira_test/on_demand_grasped"


def _wait(predicate, timeout_s: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def test_a_subscription_exists_and_delivers_only_inside_its_blocks():
    with spun_node("on_demand_subscription") as (node, spinner):
        publisher = node.create_publisher(Bool, TOPIC, 10)
        node.create_timer(0.01, lambda: publisher.publish(Bool(data=True)))  # 100 Hz, as the bridge

        def subscribed() -> bool:
            return any(i.node_name == "on_demand_subscription" for i in node.get_subscriptions_info_by_topic(TOPIC))

        arrivals: list[float] = []
        sub = OnDemandSubscription(node, Bool, TOPIC, lambda _: arrivals.append(time.monotonic()), 10)
        assert not sub.active and not subscribed()
        for _ in range(3):
            with sub.held() as opened_at:
                assert opened_at is not None and sub.active
                with sub.held() as nested:  # nested blocks share the subscription
                    assert nested is None
                assert sub.active  # the inner block leaving does not close it
                assert _wait(lambda: bool(arrivals) and arrivals[-1] > opened_at), "nothing arrived inside the block"
            assert not sub.active
            assert _wait(lambda: not subscribed()), "the subscription outlived its block"
            closed_at = time.monotonic()
            time.sleep(0.2)
            assert arrivals[-1] < closed_at + 0.05  # nothing arrives between blocks
        always: list[float] = []
        held = OnDemandSubscription(node, Bool, TOPIC, lambda _: always.append(1.0), 10, on_demand=False)
        assert held.active and _wait(lambda: len(always) > 3)
        with held.held() as opened_at:
            assert opened_at is None
        assert held.active  # a permanent subscription is never closed by a block

        # The suction client reads a current grasp signal as soon as its block opens.
        suction = SuctionClient(node, grasped_topic=TOPIC, on_demand=True)
        assert not suction.grasped
        with suction.listening():
            assert suction.grasped
        assert spinner.is_alive()
