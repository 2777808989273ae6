"""Plan the wrist-camera capture: N camera poses on a circle over the workspace, solved by IK.

Every camera looks at the circle's centre; its roll about the optical axis is left free
(5-DoF IK), which is what makes a full circle reachable with a camera beside the flange.
The poses are visited in circle order from the one nearest the arm, in the direction that
moves the joints least, each IK warm-started from its neighbour. Planning checks every
pose before anything moves, and names each unreachable one with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mira_common.frames import look_at_rotation, make_transform
from mira_common.ur5 import UR5_REACH_M, UR5Model

# Two neighbouring views further apart than this in any joint (plus the views' angular
# spacing on the circle) mean the IK switched branch (a wrist flip): the arm would swing
# through the workspace between two photos.
MAX_JOINT_STEP_RAD = 1.5
# More views than this is a malformed request, not a capture (each is a move and a photo).
MAX_VIEWS = 360


@dataclass(frozen=True)
class CirclePath:
    center_m: tuple[float, float, float] = (0.5, 0.0, 0.0)  # look-at point, base_link
    radius_m: float = 0.25
    height_m: float = 0.4  # camera height above base_link's xy plane
    num_views: int = 30

    def validate(self) -> None:
        """ValueError naming the goal's field (``num_views``, ``radius_m``, ``height_m``, ``center``)."""
        if not 1 <= self.num_views <= MAX_VIEWS:
            raise ValueError(f"num_views must be 1..{MAX_VIEWS}, got {self.num_views}")
        if not np.all(np.isfinite(self.center_m)):
            raise ValueError(f"center must be finite, got {list(self.center_m)}")
        for name, value in (("radius_m", self.radius_m), ("height_m", self.height_m)):
            if not np.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
        if self.radius_m <= 0.0:
            raise ValueError(f"radius_m must be positive, got {self.radius_m} m")
        for name, value in (("radius_m", self.radius_m), ("height_m", self.height_m)):
            # Far past any arm: refused here, before IK meets numbers it cannot invert.
            if abs(value) > 2.0 * UR5_REACH_M:
                raise ValueError(f"{name} of {value} m is beyond reach (UR5 reach {UR5_REACH_M} m)")

    def camera_targets(self) -> list[np.ndarray]:
        """T_base_camera targets around the circle (angle 0 on base +x of the centre, counter-clockwise)."""
        self.validate()
        c = np.asarray(self.center_m, dtype=float)
        targets = []
        for i in range(self.num_views):
            a = 2.0 * np.pi * i / self.num_views
            eye = np.array([c[0] + self.radius_m * np.cos(a), c[1] + self.radius_m * np.sin(a), self.height_m])
            targets.append(make_transform(look_at_rotation(eye, c), eye))
        return targets


@dataclass(frozen=True)
class PoseFailure:
    view: int
    reason: str


class UnreachablePath(ValueError):
    def __init__(self, failures: list[PoseFailure], num_views: int) -> None:
        self.failures = failures
        listed = "; ".join(f"view {f.view}: {f.reason}" for f in failures[:8])
        more = f" (and {len(failures) - 8} more)" if len(failures) > 8 else ""
        super().__init__(f"{len(failures)} of {num_views} capture poses are unreachable: {listed}{more}")


@dataclass(frozen=True)
class CapturePlan:
    order: list[int]  # view indices on the circle, in visiting order
    joint_positions: np.ndarray  # (N, 6) IK solutions in visiting order
    T_base_camera_targets: np.ndarray  # (N, 4, 4) in visiting order
    max_joint_step_rad: float  # largest joint change between consecutive views


def link_heights_ok(model: UR5Model, q: np.ndarray, table_z_m: float, clearance_m: float) -> str:
    """'' if every arm link origin and the camera stay clearance_m above the table, else why not."""
    for name, z in model.link_heights(q):
        if z < table_z_m + clearance_m:
            return f"{name} would be {z - table_z_m:.3f} m above the table (minimum {clearance_m:.3f} m)"
    return ""


def plan_capture(
    path: CirclePath,
    model: UR5Model,
    T_flange_camera: np.ndarray,
    q_start: np.ndarray,
    table_z_m: float = 0.0,
    clearance_m: float = 0.05,
) -> CapturePlan:
    """Solve and order the capture; raises UnreachablePath (or ValueError) before any motion."""
    targets = path.camera_targets()
    n = len(targets)
    low = [i for i, T in enumerate(targets) if T[2, 3] < table_z_m + clearance_m]
    if low:
        raise UnreachablePath(
            [PoseFailure(i, f"camera height {targets[i][2, 3]:.3f} m is below the table clearance") for i in low], n
        )
    # Start at the view nearest the current camera position; try both directions around the circle.
    cam_now = model.fk(q_start, T_flange_camera)[:3, 3]
    first = int(np.argmin([np.linalg.norm(T[:3, 3] - cam_now) for T in targets]))
    best: CapturePlan | None = None
    best_failures: list[PoseFailure] | None = None
    max_step = MAX_JOINT_STEP_RAD + 2.0 * np.pi / n
    for direction in (1, -1):
        order = [(first + direction * k) % n for k in range(n)]
        q = np.asarray(q_start, dtype=float)
        solutions, failures = [], []
        for view in order:
            sol = model.solve_ik(targets[view], q, T_flange_camera, free_roll=True)
            if not sol.success:
                failures.append(PoseFailure(view, sol.message))
                continue
            reason = link_heights_ok(model, sol.q, table_z_m, clearance_m)
            if reason:
                failures.append(PoseFailure(view, reason))
                continue
            if solutions and np.abs(sol.q - solutions[-1]).max() > max_step:
                failures.append(PoseFailure(view, "IK changes branch here (a wrist flip between neighbouring views)"))
                continue
            solutions.append(sol.q)
            q = sol.q
        if failures:
            if best_failures is None or len(failures) < len(best_failures):
                best_failures = failures
            continue
        Q = np.array(solutions)
        steps = np.abs(np.diff(np.vstack([q_start, Q]), axis=0)).max(axis=1)
        plan = CapturePlan(order, Q, np.array([targets[v] for v in order]), float(steps[1:].max(initial=0.0)))
        if best is None or np.abs(np.diff(Q, axis=0)).sum() < np.abs(np.diff(best.joint_positions, axis=0)).sum():
            best = plan
    if best is None:
        raise UnreachablePath(sorted(best_failures or [], key=lambda f: f.view), n)
    return best
