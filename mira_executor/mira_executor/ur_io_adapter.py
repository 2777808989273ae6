"""Hardware path: ``/mira/suction`` and ``/mira/suction/grasped`` on the UR controller's IO,
and the controller's safety mode as ``/mira/safety_mode``.

Runs beside the Universal Robots ROS 2 driver on the real cell and gives the rest of the
graph the same interfaces the sim bridge gives. ``ur_msgs`` and ``ur_dashboard_msgs`` are
imported here only: they are not on PyPI, so the pip environment never loads this node.
"""

from __future__ import annotations

import threading
import time

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from std_msgs.msg import Bool, String
from std_srvs.srv import SetBool
from ur_dashboard_msgs.msg import SafetyMode
from ur_msgs.msg import IOStates
from ur_msgs.srv import SetIO

from mira_common.driver_state import LATCHED, SAFETY_MODE_TOPIC, safety_mode_name
from mira_common.node_runner import run_node
from mira_executor.ur_io import SuctionIOConfig, grasped_from_digital_inputs, valve_request


class URSuctionAdapter(Node):
    def __init__(self) -> None:
        super().__init__("ur_io_adapter")
        p = self.declare_parameter
        self.config = SuctionIOConfig(
            valve_pin=p("valve_pin", 0).value,
            sensor_pin=p("sensor_pin", 0).value,
            sensor_active_high=p("sensor_active_high", True).value,
        )
        self.timeout_s = p("set_io_timeout_s", 2.0).value
        clients = ReentrantCallbackGroup()
        self.set_io = self.create_client(SetIO, "/io_and_status_controller/set_io", callback_group=clients)
        self.grasped_pub = self.create_publisher(Bool, "/mira/suction/grasped", 10)
        self.create_subscription(
            IOStates, "/io_and_status_controller/io_states", self.on_io, 10, callback_group=clients
        )
        self.create_service(SetBool, "/mira/suction", self.on_suction, callback_group=MutuallyExclusiveCallbackGroup())
        # The driver's safety mode (latched, sent on change), republished by name for the graph.
        self.safety_pub = self.create_publisher(String, SAFETY_MODE_TOPIC, LATCHED)
        self.create_subscription(
            SafetyMode, "/io_and_status_controller/safety_mode", self.on_safety_mode, LATCHED, callback_group=clients
        )
        self.lock = threading.Lock()
        self.grasped = False
        self.get_logger().info(f"UR suction adapter ready: {self.config}")

    def on_io(self, msg: IOStates) -> None:
        state = grasped_from_digital_inputs(((d.pin, d.state) for d in msg.digital_in_states), self.config)
        if state is None:
            return
        with self.lock:
            self.grasped = state
        self.grasped_pub.publish(Bool(data=state))

    def on_safety_mode(self, msg: SafetyMode) -> None:
        self.safety_pub.publish(String(data=safety_mode_name(msg.mode)))

    def on_suction(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        fun, pin, state = valve_request(bool(request.data), self.config)
        if not self.set_io.wait_for_service(timeout_sec=self.timeout_s):
            response.success, response.message = False, "/io_and_status_controller/set_io is not available"
            return response
        future = self.set_io.call_async(SetIO.Request(fun=fun, pin=pin, state=state))
        deadline = time.monotonic() + self.timeout_s
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.005)
        if not future.done() or not future.result().success:
            response.success, response.message = False, f"setting digital output {pin} failed or timed out"
            return response
        with self.lock:
            held = self.grasped
        response.success = True
        response.message = (
            f"valve {'open' if request.data else 'closed'} (DO {pin}); vacuum {'sealed' if held else 'open'}"
        )
        return response


def main(args: list[str] | None = None) -> None:
    run_node(URSuctionAdapter, args, num_threads=3)


if __name__ == "__main__":
    main()
