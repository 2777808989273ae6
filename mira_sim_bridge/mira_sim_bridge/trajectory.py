"""Joint trajectories as the UR driver's scaled_joint_trajectory_controller takes them.

Validation is strict because a trajectory that would be clipped or jump on the real arm
must be refused in simulation too: unknown or missing joints, non-finite values, positions
outside the limits, times that do not increase, and segments faster than the joint
velocity limits are all rejected with the reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# Average segment speed may exceed the limit by this factor before a trajectory is refused;
# it absorbs rounding in clients that plan exactly at the limit.
VELOCITY_SLACK = 1.01
# A first point at time zero is allowed only if it is (nearly) where the arm already is.
START_POSITION_TOLERANCE_RAD = 1e-3


class TrajectoryRejected(ValueError):
    """The trajectory cannot be executed; the message says why."""


@dataclass(frozen=True)
class JointLimits:
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray  # rad/s


@dataclass(frozen=True)
class JointTrajectoryPlan:
    """A validated trajectory in the controller's joint order, starting at ``start_time_s``."""

    start_time_s: float
    times_s: np.ndarray  # (K + 1,) from 0: the first knot is the arm's position at the start
    positions: np.ndarray  # (K + 1, J)
    velocities: np.ndarray | None  # (K + 1, J) when every point gave velocities (cubic), else None

    @property
    def end_time_s(self) -> float:
        return self.start_time_s + float(self.times_s[-1])

    @property
    def final_positions(self) -> np.ndarray:
        return self.positions[-1].copy()

    def sample(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Commanded (positions, velocities) at absolute ``time_s``; holds the end afterwards."""
        t = float(np.clip(time_s - self.start_time_s, 0.0, self.times_s[-1]))
        k = int(np.clip(np.searchsorted(self.times_s, t, side="right") - 1, 0, len(self.times_s) - 2))
        t0, t1 = self.times_s[k], self.times_s[k + 1]
        h = t1 - t0
        s = (t - t0) / h
        p0, p1 = self.positions[k], self.positions[k + 1]
        if self.velocities is None:
            q = p0 + s * (p1 - p0)
            qd = (p1 - p0) / h if time_s - self.start_time_s < self.times_s[-1] else np.zeros_like(p0)
            return q, qd
        v0, v1 = self.velocities[k], self.velocities[k + 1]
        # Cubic Hermite segment through both knots with the given velocities.
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        q = h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1
        d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        qd = (d00 * p0 + d10 * h * v0 + d01 * p1 + d11 * h * v1) / h
        return q, qd


def plan_trajectory(
    joint_names: Sequence[str],
    times_from_start_s: Sequence[float],
    positions: Sequence[Sequence[float]],
    velocities: Sequence[Sequence[float]] | None,
    controller_joints: Sequence[str],
    limits: JointLimits,
    current_positions: np.ndarray,
    start_time_s: float,
) -> JointTrajectoryPlan:
    """Validate a trajectory message's content and turn it into a plan, or raise TrajectoryRejected."""
    names = list(joint_names)
    unknown = [n for n in names if n not in controller_joints]
    if unknown:
        raise TrajectoryRejected(f"unknown joints {unknown}; this controller drives {list(controller_joints)}")
    if len(set(names)) != len(names):
        raise TrajectoryRejected(f"duplicate joint names in {names}")
    missing = [n for n in controller_joints if n not in names]
    if missing:
        raise TrajectoryRejected(f"joints {missing} missing: every point must command all {len(controller_joints)}")
    if len(times_from_start_s) == 0:
        raise TrajectoryRejected("trajectory has no points")
    order = [names.index(n) for n in controller_joints]
    try:
        P = np.asarray(positions, dtype=float)[:, order]
    except (ValueError, IndexError) as exc:
        raise TrajectoryRejected(f"each point needs {len(names)} positions ({exc})") from None
    T = np.asarray(times_from_start_s, dtype=float)
    V = None
    if velocities is not None and all(len(v) > 0 for v in velocities):
        try:
            V = np.asarray(velocities, dtype=float)[:, order]
        except (ValueError, IndexError) as exc:
            raise TrajectoryRejected(f"each point needs {len(names)} velocities or none ({exc})") from None
    if not np.all(np.isfinite(P)) or not np.all(np.isfinite(T)) or (V is not None and not np.all(np.isfinite(V))):
        raise TrajectoryRejected("trajectory contains NaN or infinite values")
    if not np.isfinite(start_time_s):
        raise TrajectoryRejected("start time is not finite")
    if np.any(T < 0.0) or np.any(np.diff(T) <= 0.0):
        raise TrajectoryRejected(f"time_from_start must be non-negative and strictly increasing, got {T.tolist()}")
    below = np.argwhere(P < limits.lower)
    above = np.argwhere(P > limits.upper)
    if len(below) or len(above):
        k, j = (below if len(below) else above)[0]
        raise TrajectoryRejected(
            f"point {k}: {controller_joints[j]} = {P[k, j]:.4f} rad is outside its limits "
            f"[{limits.lower[j]:.4f}, {limits.upper[j]:.4f}]"
        )
    if V is not None and np.any(np.abs(V) > limits.velocity * VELOCITY_SLACK):
        k, j = np.argwhere(np.abs(V) > limits.velocity * VELOCITY_SLACK)[0]
        raise TrajectoryRejected(
            f"point {k}: {controller_joints[j]} velocity {V[k, j]:.3f} rad/s exceeds {limits.velocity[j]:.3f}"
        )
    q0 = np.asarray(current_positions, dtype=float)
    if T[0] == 0.0:
        if np.max(np.abs(P[0] - q0)) > START_POSITION_TOLERANCE_RAD:
            raise TrajectoryRejected("first point has time_from_start 0 but is not the current position")
        T, P, V = T[1:], P[1:], (V[1:] if V is not None else None)
        if len(T) == 0:
            raise TrajectoryRejected("trajectory holds only the current position")
    times = np.concatenate([[0.0], T])
    knots = np.vstack([q0, P])
    speeds = np.abs(np.diff(knots, axis=0)) / np.diff(times)[:, None]
    too_fast = np.argwhere(speeds > limits.velocity * VELOCITY_SLACK)
    if len(too_fast):
        k, j = too_fast[0]
        raise TrajectoryRejected(
            f"segment to point {k}: {controller_joints[j]} would move at {speeds[k, j]:.3f} rad/s, "
            f"limit {limits.velocity[j]:.3f}"
        )
    vels = None if V is None else np.vstack([np.zeros_like(q0), V])
    return JointTrajectoryPlan(start_time_s=float(start_time_s), times_s=times, positions=knots, velocities=vels)


def hold_plan(positions: np.ndarray, time_s: float) -> JointTrajectoryPlan:
    """A plan that keeps the arm where it is."""
    q = np.asarray(positions, dtype=float)
    return JointTrajectoryPlan(time_s, np.array([0.0, 1e-3]), np.vstack([q, q]), None)
