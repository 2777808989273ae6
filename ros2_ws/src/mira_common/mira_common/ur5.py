"""The UR5 kinematic model (from example-robot-data's URDF) with forward and inverse kinematics.

Every package that moves the arm or records a pose uses this one model, so the bridge's
pybullet robot, the capture node's IK and the executor's IK agree by construction.
"""

from __future__ import annotations

import sysconfig
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

UR5_JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
BASE_FRAME = "base_link"
FLANGE_FRAME = "tool0"
# Distance from the shoulder joint that the flange can reach (UR5 data sheet: 850 mm).
UR5_REACH_M = 0.85
# A comfortable configuration above the table: the tool points down over the workspace.
HOME_JOINT_POSITIONS = np.array([0.0, -1.9, 1.9, -1.571, -1.571, 0.0])


def example_robot_data_dir() -> Path:
    """Root of example-robot-data's files (installed as data inside site-packages)."""
    for key in ("purelib", "platlib"):
        candidate = Path(sysconfig.get_paths()[key]) / "cmeel.prefix/share/example-robot-data"
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError("example-robot-data is not installed (pip install example-robot-data)")


def ur5_urdf_path() -> Path:
    """``ur5_robot.urdf``: +-2 pi joint limits (elbow +-pi), as on the real arm."""
    return example_robot_data_dir() / "robots/ur_description/urdf/ur5_robot.urdf"


@dataclass(frozen=True)
class IKSolution:
    q: np.ndarray  # joint positions, radians, in UR5_JOINT_NAMES order
    success: bool
    position_error_m: float
    rotation_error_rad: float  # about the constrained axes only when roll is free
    iterations: int
    message: str


class UR5Model:
    """Pinocchio model of the UR5 arm; poses are ``T_base_*`` in ``base_link``, 4x4 arrays."""

    def __init__(self, urdf_path: Path | str | None = None) -> None:
        self.urdf_path = Path(urdf_path) if urdf_path else ur5_urdf_path()
        self.kinematics_file: Path | None = None  # the arm's calibration, when it is not the nominal model
        self._model = pin.buildModelFromUrdf(str(self.urdf_path))
        self._data = self._model.createData()
        names = [self._model.names[i] for i in range(1, self._model.njoints)]
        if tuple(names) != UR5_JOINT_NAMES:
            raise ValueError(f"unexpected joints in {self.urdf_path}: {names}")
        self._flange_id = self._model.getFrameId(FLANGE_FRAME)
        self._base_id = self._model.getFrameId(BASE_FRAME)
        # base_link is the world origin in this URDF; keep the offset anyway for clarity.
        pin.framesForwardKinematics(self._model, self._data, np.zeros(6))
        self._T_world_base = self._data.oMf[self._base_id].homogeneous.copy()
        self._T_base_world = np.linalg.inv(self._T_world_base)
        self.lower_limits = self._model.lowerPositionLimit.copy()
        self.upper_limits = self._model.upperPositionLimit.copy()
        self.velocity_limits = self._model.velocityLimit.copy()  # rad/s

    @classmethod
    def from_kinematics_file(cls, path: Path | str = "") -> UR5Model:
        """The nominal model for "", else the arm's own: its ur_calibration file (mira_common.ur_kinematics)."""
        if not path:
            return cls()
        import tempfile

        from mira_common.ur_kinematics import calibrated_urdf, load_ur_calibration

        text = calibrated_urdf(ur5_urdf_path().read_text(), load_ur_calibration(path))
        with tempfile.TemporaryDirectory(prefix="mira_ur5_") as directory:
            urdf = Path(directory) / "ur5_calibrated.urdf"
            urdf.write_text(text)
            model = cls(urdf)
        model.kinematics_file = Path(path)
        return model

    @property
    def joint_names(self) -> tuple[str, ...]:
        return UR5_JOINT_NAMES

    def within_limits(self, q: np.ndarray, margin_rad: float = 0.0) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower_limits + margin_rad) and np.all(q <= self.upper_limits - margin_rad))

    def fk(self, q: np.ndarray, T_flange_frame: np.ndarray | None = None) -> np.ndarray:
        """Pose of the flange (``tool0``), or of a frame rigidly attached to it, in ``base_link``."""
        pin.framesForwardKinematics(self._model, self._data, np.asarray(q, dtype=float))
        T = self._T_base_world @ self._data.oMf[self._flange_id].homogeneous
        return T if T_flange_frame is None else T @ T_flange_frame

    def link_heights(self, q: np.ndarray) -> list[tuple[str, float]]:
        """(link name, z of its origin in base_link) for the moving links; for clearance checks."""
        pin.framesForwardKinematics(self._model, self._data, np.asarray(q, dtype=float))
        heights = []
        for frame in self._model.frames:
            if frame.type == pin.FrameType.BODY and frame.parentJoint >= 2:  # links that move with the arm
                T = self._T_base_world @ self._data.oMf[self._model.getFrameId(frame.name)].homogeneous
                heights.append((frame.name, float(T[2, 3])))
        return heights

    def solve_ik(
        self,
        T_base_target: np.ndarray,
        q_seed: np.ndarray,
        T_flange_frame: np.ndarray | None = None,
        free_roll: bool = False,
        max_iterations: int = 300,
        position_tolerance_m: float = 1e-5,
        rotation_tolerance_rad: float = 1e-4,
        damping: float = 1e-4,
    ) -> IKSolution:
        """Damped least squares on the SE(3) log error of ``frame`` (flange x ``T_flange_frame``).

        ``free_roll`` leaves the rotation about the frame's z axis free (5-DoF), which is how
        a camera looking at a point or an axisymmetric suction cup is constrained.
        The answer respects joint limits and is wrapped to lie nearest the seed.
        """
        T_flange_frame = np.eye(4) if T_flange_frame is None else np.asarray(T_flange_frame, dtype=float)
        if not np.all(np.isfinite(T_base_target)):
            return IKSolution(np.asarray(q_seed, float), False, np.inf, np.inf, 0, "target pose is not finite")
        oMtarget = pin.SE3(self._T_world_base @ T_base_target)
        frame_offset = pin.SE3(T_flange_frame)
        # Jacobian of the offset frame from the flange's, both in their own (local) frames.
        offset_adjoint_inv = frame_offset.inverse().toActionMatrix()
        rows = [0, 1, 2, 3, 4] if free_roll else [0, 1, 2, 3, 4, 5]
        q = np.clip(np.asarray(q_seed, dtype=float), self.lower_limits, self.upper_limits)
        pos_err = rot_err = np.inf
        for iteration in range(1, max_iterations + 1):
            pin.framesForwardKinematics(self._model, self._data, q)
            oMframe = self._data.oMf[self._flange_id] * frame_offset
            frame_M_target = oMframe.actInv(oMtarget)
            err = pin.log6(frame_M_target).vector  # (v, w) in the frame's own axes
            pos_err = float(np.linalg.norm(frame_M_target.translation))
            z_now = np.array([0.0, 0.0, 1.0])
            rot_err = (
                float(np.arccos(np.clip(frame_M_target.rotation[:, 2] @ z_now, -1.0, 1.0)))
                if free_roll
                else float(np.linalg.norm(err[3:]))
            )
            if pos_err < position_tolerance_m and rot_err < rotation_tolerance_rad:
                break
            J_flange = pin.computeFrameJacobian(self._model, self._data, q, self._flange_id, pin.LOCAL)
            J = pin.Jlog6(frame_M_target.inverse()) @ offset_adjoint_inv @ J_flange
            J, e = J[rows], err[rows]
            dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(len(rows)), e)
            q = np.clip(pin.integrate(self._model, q, dq), self.lower_limits, self.upper_limits)
        success = pos_err < position_tolerance_m and rot_err < rotation_tolerance_rad
        q = self._wrap_towards(q, np.asarray(q_seed, dtype=float))
        residual = f"residual {pos_err * 1e3:.1f} mm, {np.degrees(rot_err):.1f} deg"
        at_limit = [
            UR5_JOINT_NAMES[i]
            for i in range(6)
            if np.isclose(q[i], self.lower_limits[i]) or np.isclose(q[i], self.upper_limits[i])
        ]
        shoulder = self._T_base_world @ self._data.oMi[2].homogeneous  # shoulder_lift joint: the reach sphere's centre
        reach_m = float(np.linalg.norm((T_base_target @ T_flange_frame)[:3, 3] - shoulder[:3, 3]))
        if success:
            message = "ok"
        elif reach_m > UR5_REACH_M:
            message = f"beyond reach: the flange would be {reach_m:.2f} m from the shoulder (UR5 reach {UR5_REACH_M} m)"
        elif at_limit:
            message = f"no solution within joint limits ({', '.join(at_limit)} at a limit; {residual})"
        else:
            message = f"no IK solution ({residual})"
        return IKSolution(q, success, pos_err, rot_err, iteration, message)

    def _wrap_towards(self, q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
        """Shift each joint by multiples of 2 pi towards ``q_ref`` while staying within limits."""
        out = q.copy()
        for i in range(6):
            k = np.round((q_ref[i] - q[i]) / (2 * np.pi))
            candidate = q[i] + 2 * np.pi * k
            if self.lower_limits[i] <= candidate <= self.upper_limits[i]:
                out[i] = candidate
        return out
