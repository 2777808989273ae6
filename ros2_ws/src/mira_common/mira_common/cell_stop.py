"""The cell's stop: ``/mira/stop`` (std_srvs/Trigger) stops any motion of the cell, whoever
started it. The executor node serves it: it cancels its own cycle (and the capture or fit that
cycle is waiting on), holds the arm, and announces the stop on ``STOP_TOPIC`` so that a capture
started by anyone else ends too. Not an emergency stop: that is the robot's own, wired circuit.
"""

from __future__ import annotations

from collections.abc import Callable

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Empty

STOP_SERVICE = "/mira/stop"
STOP_TOPIC = "/mira/stop_requested"
_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def stop_announcer(node: Node):
    """A publisher of stop announcements (``publish(Empty())``)."""
    return node.create_publisher(Empty, STOP_TOPIC, _QOS)


def on_stop_announced(node: Node, callback: Callable[[], None], callback_group=None):
    """Call ``callback`` (no arguments) whenever the cell's stop is announced."""
    return node.create_subscription(Empty, STOP_TOPIC, lambda _msg: callback(), _QOS, callback_group=callback_group)
