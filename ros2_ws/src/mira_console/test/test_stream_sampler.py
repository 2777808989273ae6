"""The console's streams are sampled: the newest message ten times a second, not every one."""

from __future__ import annotations

import time

from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int32

from mira_common.testing import spun_node
from mira_console.stream_sampler import StreamSampler

TOPIC = "/mira_test/sampled_stream"


def test_a_100_hz_stream_is_taken_at_the_sampling_rate_and_the_newest_arrives():
    with spun_node("sampled_stream_publisher") as (node, _):
        sampler = StreamSampler("sampled_stream_reader", rate_hz=10.0, context=node.context)
        try:
            received: list[int] = []
            qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
            sampler.node.create_subscription(Int32, TOPIC, lambda m: received.append(m.data), qos)
            publisher = node.create_publisher(Int32, TOPIC, 10)
            deadline = time.monotonic() + 5.0
            while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
                time.sleep(0.05)
            published = 0
            started = time.monotonic()
            while time.monotonic() - started < 2.0:  # 100 Hz, as the sim cell's joint states
                publisher.publish(Int32(data=published))
                published += 1
                time.sleep(0.01)
            last = published - 1
            deadline = time.monotonic() + 1.0
            while (not received or received[-1] != last) and time.monotonic() < deadline:
                time.sleep(0.02)
        finally:
            sampler.stop()
    assert published > 120
    assert 12 <= len(received) <= 30, f"{len(received)} callbacks for {published} messages in 2 s at 10 Hz"
    assert received[-1] == last, "the newest message was not delivered"
    assert received == sorted(received)
