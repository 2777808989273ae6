"""Drive the UR5 over the UR driver's topics, from inside any rclpy node.

Attach an ``ArmClient`` to a node (composition, as pymoveit2 does): it subscribes to
``/joint_states`` and publishes on the scaled joint trajectory controller's topic.

``on_demand=True`` subscribes only inside ``with arm.listening():`` blocks (the capture and the
primitive open one around their motion; ``mira_common.on_demand_subscription`` says why).

Its blocking calls wait on state that the subscription updates, so the node must spin in a
multi-threaded executor (``PooledExecutor``) and the caller must not be in the client's callback group.
The same client drives the pybullet bridge and the real arm.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from mira_common.driver_state import (
    PROGRAM_STOPPED_MESSAGE,
    ProgramState,
    SafetyState,
    SpeedScaling,
    stopped_message,
)
from mira_common.on_demand_subscription import OnDemandSubscription
from mira_common.ros_conversions import duration_to_msg, time_from_msg, ur5_positions_from_msg
from mira_common.ur5 import UR5_JOINT_NAMES, UR5Model

TRAJECTORY_TOPIC = "/scaled_joint_trajectory_controller/joint_trajectory"
JOINT_STATES_TOPIC = "/joint_states"
# Peak speed of the quintic (minimum-jerk) time scaling relative to its average speed.
QUINTIC_PEAK_RATIO = 1.875
# Below this speed scaling the controller is as good as paused; a move paused this long fails.
PAUSED_SCALING = 0.005
PAUSED_LIMIT_S = 60.0


@dataclass(frozen=True)
class JointSample:
    positions: np.ndarray
    velocities: np.ndarray
    stamp_s: float  # the publisher's stamp
    received_s: float  # local monotonic time of arrival


@dataclass(frozen=True)
class MotionResult:
    success: bool
    message: str
    final: JointSample | None = None
    stopped_early: bool = False  # ``until`` fired before the target was reached
    states_stopped: bool = False  # failed because joint states stopped arriving mid-move
    cancelled: bool = False  # failed because ``cancel()`` was called
    refused: bool = False  # refused before motion (the path leaves the joint limits)
    program_stopped: bool = False  # the program is not running or the arm is safety-stopped (refused, or mid-move)
    max_state_gap_s: float = 0.0  # longest wait between two joint states during this move


class MotionCancelled(Exception):
    pass


def quintic_trajectory(q_start: np.ndarray, q_goal: np.ndarray, duration_s: float, n_points: int) -> JointTrajectory:
    """Minimum-jerk joint trajectory (positions and velocities) from ``q_start`` to ``q_goal``."""
    msg = JointTrajectory(joint_names=list(UR5_JOINT_NAMES))
    dq = q_goal - q_start
    for k in range(1, n_points + 1):
        tau = k / n_points
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration_s
        t = tau * duration_s
        point = JointTrajectoryPoint(
            positions=[float(v) for v in q_start + s * dq],
            velocities=[float(v) for v in ds * dq],
            time_from_start=duration_to_msg(t),
        )
        msg.points.append(point)
    return msg


def stopped_arriving_message(timeout_s: float, received: int, last: JointSample | None) -> str:
    """Why a move failed when its joint states stopped: with what arrived before, so that a stall
    can be told apart from a driver that never answered (and matched against the driver's log by
    the last state's stamp, publisher's clock)."""
    if last is None:
        return f"{JOINT_STATES_TOPIC} stopped arriving for {timeout_s:.1f} s (none received before)"
    return (
        f"{JOINT_STATES_TOPIC} stopped arriving for {timeout_s:.1f} s ({received} received during this move; "
        f"the last {time.monotonic() - last.received_s:.1f} s ago, stamped {last.stamp_s:.3f} s)"
    )


class ArmClient:
    def __init__(
        self,
        node: Node,
        model: UR5Model | None = None,
        joint_states_topic: str = JOINT_STATES_TOPIC,
        trajectory_topic: str = TRAJECTORY_TOPIC,
        history_length: int = 500,
        on_demand: bool = False,
    ) -> None:
        self.node = node
        self.model = model or UR5Model()
        self.callback_group = ReentrantCallbackGroup()
        self._cond = threading.Condition()
        self._latest: JointSample | None = None
        self._history: deque[JointSample] = deque(maxlen=history_length)
        self._cancel = threading.Event()
        self._max_state_gap_s = 0.0  # over the moves since the last take_max_state_gap_s()
        self.on_demand = on_demand
        self._joint_states = OnDemandSubscription(
            node,
            JointState,
            joint_states_topic,
            self._on_joint_state,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
            self.callback_group,
            on_demand,
        )
        self._pub = node.create_publisher(JointTrajectory, trajectory_topic, 10)
        self.program = ProgramState(node, self.callback_group)
        self.speed_scaling = SpeedScaling(node, self.callback_group, on_demand)
        self.safety = SafetyState(node, self.callback_group)

    @contextmanager
    def listening(self, first_state_timeout_s: float = 5.0) -> Iterator[None]:
        """Hold the ``/joint_states`` subscription for the block (nested blocks share it).

        A fresh subscription waits up to ``first_state_timeout_s`` for its first state (DDS
        matching); callers then wait for states as always and report a missing driver themselves.
        Without ``on_demand`` the subscription is always held and this does nothing.
        """
        with self._joint_states.held() as opened_at, self.speed_scaling.held():
            if opened_at is not None:
                self.wait_for_joint_state(first_state_timeout_s, newer_than_s=opened_at)
            yield

    def _on_joint_state(self, msg: JointState) -> None:
        try:
            q = ur5_positions_from_msg(msg)
        except ValueError:
            return
        index = {n: i for i, n in enumerate(msg.name)}
        qd = np.array([msg.velocity[index[n]] for n in UR5_JOINT_NAMES]) if len(msg.velocity) == len(msg.name) else None
        sample = JointSample(
            q, qd if qd is not None else np.zeros(6), time_from_msg(msg.header.stamp), time.monotonic()
        )
        with self._cond:
            self._latest = sample
            self._history.append(sample)
            self._cond.notify_all()

    # -- state ----------------------------------------------------------------------------
    def latest(self) -> JointSample | None:
        with self._cond:
            return self._latest

    def sample_near(self, stamp_s: float) -> JointSample | None:
        """The received joint state whose stamp is nearest ``stamp_s`` (publisher's clock)."""
        with self._cond:
            if not self._history:
                return None
            return min(self._history, key=lambda s: abs(s.stamp_s - stamp_s))

    def wait_for_joint_state(self, timeout_s: float, newer_than_s: float = -np.inf) -> JointSample | None:
        """The next joint state received after local monotonic time ``newer_than_s``; None on timeout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._latest is None or self._latest.received_s <= newer_than_s:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or not self._cond.wait(remaining):
                    return None
            return self._latest

    def take_max_state_gap_s(self) -> float:
        """The longest gap between two joint states inside any move since the last call (the
        stream as this client saw it), and start counting again."""
        with self._cond:
            gap, self._max_state_gap_s = self._max_state_gap_s, 0.0
        return gap

    def _note_gap(self, gap_s: float) -> None:
        with self._cond:
            self._max_state_gap_s = max(self._max_state_gap_s, gap_s)

    def cancel(self) -> None:
        """Make the running motion stop the arm and return (thread-safe)."""
        self._cancel.set()
        self.stop()

    def clear_cancel(self) -> None:
        self._cancel.clear()

    # -- motion ---------------------------------------------------------------------------
    def stop(self) -> None:
        """An empty trajectory: the controller holds the current position."""
        self._pub.publish(JointTrajectory(joint_names=list(UR5_JOINT_NAMES)))

    def move_duration_s(self, q_start: np.ndarray, q_goal: np.ndarray, speed_fraction: float) -> float:
        per_joint = np.abs(q_goal - q_start) / (self.model.velocity_limits * speed_fraction)
        return float(max(0.2, QUINTIC_PEAK_RATIO * per_joint.max()))

    def move_to(
        self,
        q_goal: np.ndarray,
        speed_fraction: float = 0.5,
        until: Callable[[], bool] | None = None,
        **wait_kwargs: float,
    ) -> MotionResult:
        """Move to ``q_goal`` along a minimum-jerk joint path and wait until the arm settles there.

        ``until`` is polled while moving; when it returns True the arm is stopped where it is
        and the result has ``stopped_early``. Fails (after stopping the arm) when joint
        states stop arriving, the target is not reached in time, or ``cancel()`` is called.
        """
        q_goal = np.asarray(q_goal, dtype=float)
        start = self.wait_for_joint_state(wait_kwargs.get("state_timeout_s", 3.0), newer_than_s=time.monotonic())
        if start is None:
            return MotionResult(False, f"no {JOINT_STATES_TOPIC} received")
        duration = self.move_duration_s(start.positions, q_goal, speed_fraction)
        msg = quintic_trajectory(start.positions, q_goal, duration, max(2, int(duration / 0.05)))
        return self._execute(msg, q_goal, duration, until, **wait_kwargs)

    def move_along(
        self,
        q_path: list[np.ndarray],
        speed_fraction: float = 0.1,
        until: Callable[[], bool] | None = None,
        **wait_kwargs: float,
    ) -> MotionResult:
        """Follow a dense joint path (e.g. IK of a straight tool line) at constant joint speed."""
        start = self.wait_for_joint_state(wait_kwargs.get("state_timeout_s", 3.0), newer_than_s=time.monotonic())
        if start is None:
            return MotionResult(False, f"no {JOINT_STATES_TOPIC} received")
        knots = np.vstack([start.positions, *q_path])
        steps = np.abs(np.diff(knots, axis=0)) / (self.model.velocity_limits * speed_fraction)
        seg = np.maximum(steps.max(axis=1), 0.02)
        times = np.cumsum(seg)
        msg = JointTrajectory(joint_names=list(UR5_JOINT_NAMES))
        for q, t in zip(knots[1:], times):
            msg.points.append(JointTrajectoryPoint(positions=[float(v) for v in q], time_from_start=duration_to_msg(t)))
        return self._execute(msg, knots[-1], float(times[-1]), until, **wait_kwargs)

    def _execute(
        self,
        msg: JointTrajectory,
        q_goal: np.ndarray,
        duration_s: float,
        until: Callable[[], bool] | None,
        position_tolerance_rad: float = 1e-3,
        velocity_tolerance_rad_s: float = 1e-2,
        settle_timeout_s: float = 3.0,
        state_timeout_s: float = 3.0,
    ) -> MotionResult:
        if not self.model.within_limits(q_goal) or not all(self.model.within_limits(p.positions) for p in msg.points):
            return MotionResult(False, f"path to {np.round(q_goal, 3).tolist()} leaves the joint limits", refused=True)
        if self._cancel.is_set():  # cancelled before this move began: it never starts
            return MotionResult(False, "motion cancelled", self.latest(), cancelled=True)
        if self.safety.stopped:  # a protective stop, an emergency stop, ...: the arm is held
            message = stopped_message(self.safety.mode)
            return MotionResult(False, message, self.latest(), refused=True, program_stopped=True)
        if self.program.stopped:  # the controller would execute nothing: send nothing
            return MotionResult(False, PROGRAM_STOPPED_MESSAGE, self.latest(), refused=True, program_stopped=True)
        last = self.latest()
        self._pub.publish(msg)
        # The controller plays the trajectory at the speed scaling: time the move in its time
        # (the settling after the trajectory's end runs at full speed).
        progress_s, clock_s, paused_since = 0.0, time.monotonic(), None
        lowest_scaling = 1.0
        received = 0  # states of this move, for the report of a stream that stops
        max_gap_s = 0.0
        try:
            while True:
                if self._cancel.is_set():
                    self.stop()
                    return MotionResult(False, "motion cancelled", last, cancelled=True, max_state_gap_s=max_gap_s)
                if self.safety.stopped or self.program.stopped:  # stopped under the move: the arm is held
                    message = stopped_message(self.safety.mode) if self.safety.stopped else PROGRAM_STOPPED_MESSAGE
                    return MotionResult(False, message, last, program_stopped=True, max_state_gap_s=max_gap_s)
                sample = self.wait_for_joint_state(state_timeout_s, newer_than_s=last.received_s if last else -np.inf)
                if sample is None:
                    self.stop()
                    max_gap_s = max(max_gap_s, time.monotonic() - last.received_s) if last else state_timeout_s
                    message = stopped_arriving_message(state_timeout_s, received, last)
                    return MotionResult(False, message, last, states_stopped=True, max_state_gap_s=max_gap_s)
                if last is not None:
                    max_gap_s = max(max_gap_s, sample.received_s - last.received_s)
                last = sample
                received += 1
                if until is not None and until():
                    self.stop()
                    final = self._settle(state_timeout_s)
                    return MotionResult(
                        True, "stopped on condition", final, stopped_early=True, max_state_gap_s=max_gap_s
                    )
                err = np.abs(sample.positions - q_goal).max()
                if err < position_tolerance_rad and np.abs(sample.velocities).max() < velocity_tolerance_rad_s:
                    return MotionResult(True, "reached", sample, max_state_gap_s=max_gap_s)
                now = time.monotonic()
                scaling = self.speed_scaling.fraction
                lowest_scaling = min(lowest_scaling, scaling)
                progress_s += (now - clock_s) * (scaling if progress_s < duration_s else 1.0)
                clock_s = now
                paused_since = (paused_since or now) if scaling < PAUSED_SCALING else None
                if paused_since is not None and now - paused_since > PAUSED_LIMIT_S:
                    self.stop()
                    return MotionResult(
                        False,
                        f"the robot has been paused for {PAUSED_LIMIT_S:.0f} s (speed scaling "
                        f"{100 * scaling:.0f} %: the pendant's speed slider, or a safeguard slowdown)",
                        sample,
                        max_state_gap_s=max_gap_s,
                    )
                if progress_s > duration_s + settle_timeout_s:
                    self.stop()
                    scaled = f" at speed scaling down to {100 * lowest_scaling:.0f} %" if lowest_scaling < 1.0 else ""
                    return MotionResult(
                        False,
                        f"target not reached within {duration_s + settle_timeout_s:.1f} s{scaled} (error {err:.4f} rad)",
                        sample,
                        max_state_gap_s=max_gap_s,
                    )
        finally:
            self._note_gap(max_gap_s)

    def _settle(
        self, state_timeout_s: float, velocity_tolerance_rad_s: float = 1e-2, max_wait_s: float = 2.0
    ) -> JointSample | None:
        """Wait until the arm is still after a stop."""
        deadline = time.monotonic() + max_wait_s
        sample = self.latest()
        while time.monotonic() < deadline:
            nxt = self.wait_for_joint_state(state_timeout_s, newer_than_s=sample.received_s if sample else -np.inf)
            if nxt is None:
                return sample
            sample = nxt
            if np.abs(sample.velocities).max() < velocity_tolerance_rad_s:
                break
        return sample
