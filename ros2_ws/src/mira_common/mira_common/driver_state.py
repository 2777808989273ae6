"""The UR driver's program state: whether the External Control program runs on the controller.

``ur_robot_driver`` publishes ``/io_and_status_controller/robot_program_running`` (std_msgs/Bool,
latched) when it changes; with the program stopped (the pendant's stop, a protective stop, a
lost connection) the controller executes nothing sent to it. The sim bridge publishes the same.
Arm clients refuse to send motion while it is known to be false, with a message that says what
to do. Never heard (no driver publishes it): unknown, and motion is allowed as before.
"""

from __future__ import annotations

import threading

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool

PROGRAM_RUNNING_TOPIC = "/io_and_status_controller/robot_program_running"
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
PROGRAM_STOPPED_MESSAGE = (
    "the robot program is not running: start the External Control program on the teach pendant "
    "(press play; after a protective stop, unlock it first), then run the cycle again"
)


class ProgramState:
    def __init__(self, node: Node, callback_group=None, topic: str = PROGRAM_RUNNING_TOPIC) -> None:
        self._lock = threading.Lock()
        self._running: bool | None = None
        # Latched and sent on change only: a permanent subscription costs nothing between changes.
        node.create_subscription(Bool, topic, self._on_state, LATCHED, callback_group=callback_group)

    def _on_state(self, msg: Bool) -> None:
        with self._lock:
            self._running = bool(msg.data)

    @property
    def running(self) -> bool | None:
        """True or False as the driver last said; None before it said anything."""
        with self._lock:
            return self._running

    @property
    def stopped(self) -> bool:
        return self.running is False
