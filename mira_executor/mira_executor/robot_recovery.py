"""``/mira/recover_robot``: bring the arm back after a protective stop, through the UR dashboard.

The steps an operator takes on the teach pendant, as the driver's dashboard services (the sim
bridge serves the same names): unlock the protective stop, wait for the safety mode to read
normal, start the program again, wait for it to run. What the dashboard cannot do is said
instead: an emergency stop is released at its button, a safeguard stop at its safety input.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from rclpy.node import Node
from std_srvs.srv import Trigger

from mira_common.arm_client import ArmClient
from mira_common.driver_state import MOVING_SAFETY_MODES, stopped_message
from mira_common.service_call import ServiceError, call_service, create_client

UNLOCK_SERVICE = "/dashboard_client/unlock_protective_stop"
PLAY_SERVICE = "/dashboard_client/play"


def _wait(condition: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


class RobotRecovery:
    def __init__(self, node: Node, arm: ArmClient, callback_group=None, timeout_s: float = 10.0) -> None:
        self.arm = arm
        self.timeout_s = timeout_s
        self.unlock = create_client(node, Trigger, UNLOCK_SERVICE, callback_group=callback_group)
        self.play = create_client(node, Trigger, PLAY_SERVICE, callback_group=callback_group)

    def _call(self, client, what: str) -> str:
        """'' when the dashboard did it, else why not."""
        try:
            response = call_service(client, Trigger.Request(), self.timeout_s, 2.0)
        except ServiceError as exc:
            return f"{what} failed: {exc} (is the UR driver's dashboard client running?); do it on the teach pendant"
        return "" if response.success else f"{what} refused by the controller: {response.message}"

    def recover(self) -> tuple[bool, str]:
        mode, program = self.arm.safety.mode, self.arm.program.running
        done = []
        if mode is not None and mode not in MOVING_SAFETY_MODES:
            if mode != "protective_stop":  # the dashboard cannot release these
                return False, f"not recovered: {stopped_message(mode)}"
            problem = self._call(self.unlock, "unlocking the protective stop")
            if problem:
                return False, problem
            if not _wait(lambda: not self.arm.safety.stopped, self.timeout_s):
                return False, f"the safety mode is still {self.arm.safety.mode} {self.timeout_s:.0f} s after the unlock"
            done.append("protective stop unlocked")
            program = self.arm.program.running
        if program is False:
            problem = self._call(self.play, "starting the program")
            if problem:
                return False, "; ".join([*done, problem])
            if not _wait(lambda: self.arm.program.running is True, self.timeout_s):
                return False, "; ".join([*done, f"the program does not run {self.timeout_s:.0f} s after play"])
            done.append("program started")
        if not done:
            return (
                True,
                f"nothing to recover: safety mode {mode or 'not reported'}, program {'running' if program else 'not reported'}",
            )
        return True, "recovered: " + ", ".join(done)
