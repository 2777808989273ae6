"""The UR driver's states that decide whether and how fast motion runs.

**Program state.**
``ur_robot_driver`` publishes ``/io_and_status_controller/robot_program_running`` (std_msgs/Bool,
latched) when it changes; with the program stopped (the pendant's stop, a protective stop, a
lost connection) the controller executes nothing sent to it. The sim bridge publishes the same.
Arm clients refuse to send motion while it is known to be false, with a message that says what
to do. Never heard (no driver publishes it): unknown, and motion is allowed as before.

**Speed scaling.** ``/speed_scaling_state_broadcaster/speed_scaling`` (std_msgs/Float64, in
percent, published periodically) is the pendant's speed slider times any safeguard slowdown;
the scaled joint trajectory controller runs trajectories that much slower (at 0 it holds the arm
mid-trajectory). Arm clients time their moves by it, so that a cell turned down to 30 % runs
slower instead of failing. Never heard: 100 %.

**Safety mode.** The controller's safety mode (normal, protective stop, safeguard stop,
emergency stop, ...) comes from ``ur_robot_driver`` as ``ur_dashboard_msgs/SafetyMode``, a
package not on PyPI: the hardware adapter (``ur_io_adapter``) republishes it for the graph as
``/mira/safety_mode`` (std_msgs/String, latched, one of ``SAFETY_MODES``), which the sim bridge
publishes directly. In any stop mode no motion is sent and a move under way ends, with a message
that says how to recover (``/mira/recover_robot`` where the dashboard allows it).
"""

from __future__ import annotations

import threading

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool, Float64, String

from mira_common.on_demand_subscription import OnDemandSubscription

PROGRAM_RUNNING_TOPIC = "/io_and_status_controller/robot_program_running"
SPEED_SCALING_TOPIC = "/speed_scaling_state_broadcaster/speed_scaling"
SAFETY_MODE_TOPIC = "/mira/safety_mode"
# ur_dashboard_msgs/SafetyMode's codes, by name; every mode but normal, reduced and recovery stops the arm.
SAFETY_MODES = {
    1: "normal",
    2: "reduced",
    3: "protective_stop",
    4: "recovery",
    5: "safeguard_stop",
    6: "system_emergency_stop",
    7: "robot_emergency_stop",
    8: "violation",
    9: "fault",
    10: "validate_joint_id",
    11: "undefined",
    12: "automatic_mode_safeguard_stop",
    13: "system_three_position_enabling_stop",
}
MOVING_SAFETY_MODES = ("normal", "reduced", "recovery")
STOPPED_MESSAGES = {
    "protective_stop": (
        "protective stop: the arm hit something or was pushed past its limits. Clear the area and make "
        "sure nothing is caught, then call /mira/recover_robot (unlocks the stop and restarts the "
        "program), or unlock it on the teach pendant and press play"
    ),
    "safeguard_stop": "safeguard stop: a safety input (door, light curtain) holds the arm; clear and reset it",
    "system_emergency_stop": "emergency stop: release the emergency stop button, then power the arm on again",
    "robot_emergency_stop": "emergency stop: release the emergency stop button, then power the arm on again",
}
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


class SpeedScaling:
    """The controller's speed scaling as a fraction (1.0 before any message). Periodic like
    ``/joint_states``: with ``on_demand`` subscribed only inside ``held()`` blocks."""

    def __init__(self, node: Node, callback_group=None, on_demand: bool = False, topic: str = SPEED_SCALING_TOPIC):
        self._lock = threading.Lock()
        self._fraction = 1.0
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
        self._subscription = OnDemandSubscription(
            node, Float64, topic, self._on_scaling, qos, callback_group, on_demand
        )

    def _on_scaling(self, msg: Float64) -> None:
        value = float(msg.data)
        if value == value:  # a NaN leaves the last good reading
            with self._lock:
                self._fraction = min(max(value / 100.0, 0.0), 1.0)

    def held(self):
        return self._subscription.held()

    @property
    def fraction(self) -> float:
        with self._lock:
            return self._fraction


def safety_mode_name(code: int) -> str:
    return SAFETY_MODES.get(int(code), "undefined")


def stopped_message(mode: str) -> str:
    return STOPPED_MESSAGES.get(
        mode, f"the robot's safety mode is {mode}: see the teach pendant, then call /mira/recover_robot"
    )


class SafetyState:
    """The cell's safety mode (``SAFETY_MODES``'s names), latched; None before anything was said."""

    def __init__(self, node: Node, callback_group=None, topic: str = SAFETY_MODE_TOPIC) -> None:
        self._lock = threading.Lock()
        self._mode: str | None = None
        node.create_subscription(String, topic, self._on_mode, LATCHED, callback_group=callback_group)

    def _on_mode(self, msg: String) -> None:
        with self._lock:
            self._mode = msg.data

    @property
    def mode(self) -> str | None:
        with self._lock:
            return self._mode

    @property
    def stopped(self) -> bool:
        mode = self.mode
        return mode is not None and mode not in MOVING_SAFETY_MODES
