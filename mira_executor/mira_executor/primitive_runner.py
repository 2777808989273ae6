"""Execute a suction pick-and-place primitive over the cell's topics and services.

The plan (waypoints of the suction tip) comes from ``mira_common.suction_primitive``; this
module solves IK for every waypoint before anything moves (an unreachable primitive is
refused whole), moves along straight tool lines for the approach and descent moves, and
drives the vacuum through ``/mira/suction``. Contact is detected the way a vacuum gripper
does: the cup seals (``/mira/suction/grasped`` turns true) during a descent with suction on.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from std_msgs.msg import Bool
from std_srvs.srv import SetBool

from mira_common.arm_client import ArmClient, MotionResult
from mira_common.cycle_failure import FailureReason
from mira_common.on_demand_subscription import OnDemandSubscription
from mira_common.primitive_planning import PrimitivePlanner, PrimitivePlanningConfig, PrimitivePlanningError
from mira_common.service_call import ServiceError, ServiceUnavailable, call_service, create_client
from mira_common.suction_primitive import Waypoint
from mira_common.ur5 import UR5Model


@dataclass
class PrimitiveResult:
    success: bool
    message: str
    stage_times_s: dict[str, float] = field(default_factory=dict)
    grasped: bool = False
    alternative: int = -1  # which of run_first's alternatives ran (-1: none; cup_turned_primitives: its turn)
    reason: str = ""  # a FailureReason when it failed


class SuctionClient:
    """The vacuum valve service and the grasp (vacuum sealed) signal.

    ``on_demand=True`` subscribes to the grasp signal only inside ``with suction.listening():``
    blocks (the primitive runner opens one around its motion): it is published at 100 Hz.
    """

    def __init__(
        self,
        node: Node,
        service: str = "/mira/suction",
        grasped_topic: str = "/mira/suction/grasped",
        on_demand: bool = False,
    ) -> None:
        self.callback_group = ReentrantCallbackGroup()
        self._client = create_client(node, SetBool, service, callback_group=self.callback_group)
        self._grasped = False
        self._grasped_stamp = 0.0  # local monotonic time of the last signal
        self._cond = threading.Condition()
        self._signal = OnDemandSubscription(
            node, Bool, grasped_topic, self._on_grasped, 10, self.callback_group, on_demand
        )
        self.service = service

    def signal_age_s(self) -> float | None:
        """Seconds since the last grasp signal arrived (None: none yet)."""
        with self._cond:
            return time.monotonic() - self._grasped_stamp if self._grasped_stamp > 0.0 else None

    def _on_grasped(self, msg: Bool) -> None:
        with self._cond:
            self._grasped = bool(msg.data)
            self._grasped_stamp = time.monotonic()
            self._cond.notify_all()

    @contextmanager
    def listening(self, first_signal_timeout_s: float = 5.0) -> Iterator[None]:
        """Hold the grasp signal's subscription for the block (see ``ArmClient.listening``); a fresh
        one waits up to ``first_signal_timeout_s`` for its first message, so ``grasped`` is current."""
        with self._signal.held() as opened_at:
            if opened_at is not None:
                self.wait_for_signal(first_signal_timeout_s, newer_than_s=opened_at)
            yield

    def wait_for_signal(self, timeout_s: float, newer_than_s: float = float("-inf")) -> bool:
        """Whether a grasp signal arrives after local monotonic time ``newer_than_s`` within the timeout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._grasped_stamp <= newer_than_s:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or not self._cond.wait(remaining):
                    return False
            return True

    @property
    def grasped(self) -> bool:
        with self._cond:
            return self._grasped

    def wait_grasped(self, value: bool, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.grasped == value:
                return True
            time.sleep(0.01)
        return self.grasped == value

    def set(self, on: bool, timeout_s: float = 5.0) -> tuple[bool, str, str]:
        """(done, message, the FailureReason of a service that did not answer or is gone, else '')."""
        try:
            response = call_service(self._client, SetBool.Request(data=on), timeout_s)
        except ServiceUnavailable as exc:
            return False, str(exc), FailureReason.NODE_LEFT
        except ServiceError as exc:
            return False, str(exc), FailureReason.NO_ANSWER
        return bool(response.success), response.message, ""


def motion_failure(result: MotionResult, suction: SuctionClient) -> str:
    """A failed motion's message; for joint states that stopped, when the grasp signal (another
    stream of the same driver) last came: recently, only the state stream stalled; long ago, the
    whole driver did."""
    if not result.states_stopped:
        return result.message
    age = suction.signal_age_s()
    return f"{result.message}; the grasp signal last arrived {'never' if age is None else f'{age:.1f} s ago'}"


def motion_failure_reason(result: MotionResult, holding: bool, picking: bool) -> FailureReason:
    """Why a move failed, for a move made ``holding`` a part (or not), ``picking`` (the descent onto it)."""
    if result.states_stopped:
        return FailureReason.TOPIC_STALLED
    if result.program_stopped:
        return FailureReason.ROBOT_NOT_READY
    if result.cancelled:
        return FailureReason.CANCELLED
    if result.refused:
        return FailureReason.SAFETY_REFUSED
    if holding:
        return FailureReason.PLACEMENT_BLOCKED
    return FailureReason.PICK_MISSED if picking else FailureReason.MOTION_BLOCKED


class SuctionPrimitiveRunner:
    def __init__(
        self,
        node: Node,
        arm: ArmClient,
        suction: SuctionClient,
        T_flange_tip: np.ndarray,
        model: UR5Model | None = None,
        transfer_speed: float = 0.5,
        linear_speed: float = 0.15,
        contact_speed: float = 0.05,
        planning: PrimitivePlanningConfig | None = None,
    ) -> None:
        self.node = node
        self.arm = arm
        self.suction = suction
        self.T_flange_tip = T_flange_tip
        self.model = model or arm.model
        self.transfer_speed = transfer_speed
        self.linear_speed = linear_speed
        self.contact_speed = contact_speed
        # The same planner the sim's oracle checks its answers with (mira_common.primitive_planning).
        self.planner = PrimitivePlanner(self.model, T_flange_tip, planning)

    def solve(
        self, alternatives: Sequence[list[Waypoint]], q_start: np.ndarray
    ) -> tuple[int, list[Waypoint], list[list[np.ndarray]], str]:
        """The first of ``alternatives`` that the shared primitive planner can execute from
        ``q_start``: (its index, its waypoints, joint paths for each, dense along straight
        moves, ''), or (-1, [], [], reason) when none can."""
        try:
            index, plan = self.planner.solve_first(alternatives, q_start)
        except PrimitivePlanningError as exc:
            return -1, [], [], str(exc)
        return index, list(plan.waypoints), [list(path) for path in plan.paths], ""

    def run(self, waypoints: list[Waypoint], progress: Callable[[str], None] | None = None) -> PrimitiveResult:
        return self.run_first([waypoints], progress)

    def run_first(
        self, alternatives: Sequence[list[Waypoint]], progress: Callable[[str], None] | None = None
    ) -> PrimitiveResult:
        """Run the first of these primitives that can be executed from where the arm is (for a
        pick and place: ``cup_turned_primitives``, alternatives that move the part alike)."""
        with self.arm.listening(), self.suction.listening():
            return self._run(alternatives, progress)

    def _run(self, alternatives: Sequence[list[Waypoint]], progress: Callable[[str], None] | None) -> PrimitiveResult:
        t_start = time.monotonic()
        times: dict[str, float] = {}
        state = self.arm.wait_for_joint_state(2.0, newer_than_s=time.monotonic())
        if state is None:
            return PrimitiveResult(
                False, "no /joint_states: is the robot driver running?", reason=FailureReason.TOPIC_STALLED
            )
        alternative, waypoints, paths, error = self.solve(alternatives, state.positions)
        times["ik"] = time.monotonic() - t_start
        if error:
            return PrimitiveResult(False, f"refused before motion: {error}", times, reason=FailureReason.SAFETY_REFUSED)
        result = self._move(waypoints, paths, progress, times, t_start)
        return dataclasses.replace(result, alternative=alternative)

    def _move(
        self,
        waypoints: list[Waypoint],
        paths: list[list[np.ndarray]],
        progress: Callable[[str], None] | None,
        times: dict[str, float],
        t_start: float,
    ) -> PrimitiveResult:
        holding = False  # a part should hang from the cup (between the grasp and the release)
        for wp, path in zip(waypoints, paths):
            t0 = time.monotonic()
            if progress:
                progress(wp.name)
            if wp.until_contact and not self.suction.grasped:
                ok, msg, plumbing = self.suction.set(True)
                if not ok:
                    return self._abort(
                        f"{wp.name}: suction on failed: {msg}", times, plumbing or FailureReason.PICK_MISSED
                    )
                result = self.arm.move_along(path, self.contact_speed, until=lambda: self.suction.grasped)
                if not result.success:
                    reason = motion_failure_reason(result, holding, picking=True)
                    return self._abort(f"{wp.name}: {motion_failure(result, self.suction)}", times, reason)
                if not self.suction.wait_grasped(True, 0.5):
                    message = f"{wp.name}: descended to the end of the approach without contact"
                    return self._abort(message, times, FailureReason.PICK_MISSED)
            else:
                result = (
                    self.arm.move_along(path, self.linear_speed)
                    if wp.linear
                    else self.arm.move_to(path[-1], self.transfer_speed)
                )
                if not result.success:
                    reason = motion_failure_reason(result, holding, picking=False)
                    return self._abort(f"{wp.name}: {motion_failure(result, self.suction)}", times, reason)
            if holding and not self.suction.grasped:
                return self._abort(f"{wp.name}: grasp lost", times, FailureReason.PART_DROPPED)
            if wp.suction is True:
                if not self.suction.grasped:
                    ok, msg, plumbing = self.suction.set(True)
                    if not ok or not self.suction.wait_grasped(True, 0.5):
                        message = f"{wp.name}: no grasp ({msg or 'vacuum did not seal'})"
                        return self._abort(message, times, plumbing or FailureReason.PICK_MISSED)
                holding = True
            elif wp.suction is False:
                ok, msg, plumbing = self.suction.set(False)
                if not ok:
                    return self._abort(
                        f"{wp.name}: release failed: {msg}", times, plumbing or FailureReason.PLACE_MISSED
                    )
                holding = False
            times[wp.name] = time.monotonic() - t0
        times["total"] = time.monotonic() - t_start
        return PrimitiveResult(True, "primitive complete", times, grasped=self.suction.grasped)

    def _abort(self, message: str, times: dict[str, float], reason: FailureReason) -> PrimitiveResult:
        """Stop the arm and make the vacuum safe before reporting the failure.

        Safe means: off when nothing is held; on while a part hangs from the cup, because
        releasing it mid-air drops it (the operator decides where it goes).
        """
        self.arm.stop()
        held = self.suction.grasped
        if not held:
            self.suction.set(False)
        note = "; part still held, suction left on" if held else ""
        return PrimitiveResult(False, message + note, times, grasped=held, reason=reason)
