"""Conversions between the core types (NumPy arrays, CaptureSet, CameraIntrinsics) and ROS messages.

Imports message packages only (no rclpy), so it is testable without a graph.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Pose
from sensor_msgs.msg import CameraInfo, Image, JointState

from mira_common.camera import CameraIntrinsics
from mira_common.capture_set import CaptureSet
from mira_common.frames import pos_quat_from_transform, transform_from_pos_quat
from mira_common.ur5 import UR5_JOINT_NAMES


def time_to_msg(seconds: float) -> Time:
    nanoseconds = round(seconds * 1e9)
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def duration_to_msg(seconds: float) -> Duration:
    nanoseconds = round(seconds * 1e9)
    return Duration(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def time_from_msg(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def rgb_to_msg(rgb: np.ndarray, stamp_s: float = 0.0, frame_id: str = "") -> Image:
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) RGB image, got {rgb.shape}")
    msg = Image(height=rgb.shape[0], width=rgb.shape[1], encoding="rgb8", is_bigendian=0, step=rgb.shape[1] * 3)
    msg.header.stamp = time_to_msg(stamp_s)
    msg.header.frame_id = frame_id
    msg.data = rgb.tobytes()
    return msg


def depth_to_msg(depth_m: np.ndarray, stamp_s: float = 0.0, frame_id: str = "") -> Image:
    depth = np.ascontiguousarray(depth_m, dtype=np.float32)
    msg = Image(height=depth.shape[0], width=depth.shape[1], encoding="32FC1", is_bigendian=0, step=depth.shape[1] * 4)
    msg.header.stamp = time_to_msg(stamp_s)
    msg.header.frame_id = frame_id
    msg.data = depth.tobytes()
    return msg


def image_from_msg(msg: Image) -> np.ndarray:
    """rgb8 -> (H, W, 3) uint8, bgr8 converted to RGB, 32FC1 -> (H, W) float32 metres."""
    if msg.encoding in ("rgb8", "bgr8"):
        if msg.step != msg.width * 3 or len(msg.data) != msg.height * msg.step:
            raise ValueError(f"{msg.encoding} image of {msg.width}x{msg.height} has step {msg.step}, {len(msg.data)} B")
        rgb = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.width, 3)
        return rgb[..., ::-1].copy() if msg.encoding == "bgr8" else rgb.copy()
    if msg.encoding == "32FC1":
        if len(msg.data) != msg.height * msg.width * 4:
            raise ValueError(f"32FC1 image of {msg.width}x{msg.height} has {len(msg.data)} B")
        return np.frombuffer(bytes(msg.data), dtype=np.float32).reshape(msg.height, msg.width).copy()
    raise ValueError(f"unsupported image encoding {msg.encoding!r} (rgb8, bgr8, 32FC1)")


def pose_to_msg(T: np.ndarray) -> Pose:
    p, q = pos_quat_from_transform(np.asarray(T, dtype=float))
    msg = Pose()
    msg.position.x, msg.position.y, msg.position.z = (float(v) for v in p)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = (float(v) for v in q)
    return msg


# A client's quaternion further than this from unit length is a bug on its side, not rounding.
QUATERNION_NORM_TOLERANCE = 1e-3


def transform_from_msg(msg: Pose) -> np.ndarray:
    """Pose message -> 4x4; raises ValueError for NaN or infinite values or a quaternion that is
    not of unit length."""
    p = (msg.position.x, msg.position.y, msg.position.z)
    q = (msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w)
    if not np.all(np.isfinite(p + q)):
        raise ValueError("pose contains NaN or infinite values")
    norm = float(np.linalg.norm(q))
    if norm < 1e-6:
        raise ValueError("pose orientation is a zero quaternion")
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise ValueError(f"pose orientation is not a unit quaternion (norm {norm:.4g})")
    return transform_from_pos_quat(p, q)


def transforms_from_msgs(poses: list[Pose], what: str = "pose") -> list[np.ndarray]:
    """Pose messages -> 4x4s; the ValueError names the first bad one ("camera pose 3: ...")."""
    out = []
    for i, pose in enumerate(poses):
        try:
            out.append(transform_from_msg(pose))
        except ValueError as exc:
            raise ValueError(f"{what} {i}: {exc}") from None
    return out


def intrinsics_to_camera_info(k: CameraIntrinsics, stamp_s: float = 0.0, frame_id: str = "") -> CameraInfo:
    msg = CameraInfo(width=k.width, height=k.height, distortion_model="plumb_bob")
    msg.header.stamp = time_to_msg(stamp_s)
    msg.header.frame_id = frame_id
    msg.d = [float(c) for c in k.distortion]
    msg.k = [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


def intrinsics_from_camera_info(msg: CameraInfo) -> CameraIntrinsics:
    """Raises ValueError for a distortion model other than plumb_bob (or none)."""
    d = [float(c) for c in msg.d]
    if msg.distortion_model not in ("plumb_bob", "") and any(d):
        raise ValueError(f"camera_info distortion model {msg.distortion_model!r} is not supported (plumb_bob is)")
    if any(d) and len(d) != 5:
        raise ValueError(f"plumb_bob camera_info needs 5 distortion coefficients, got {len(d)}")
    return CameraIntrinsics(
        width=int(msg.width),
        height=int(msg.height),
        fx=msg.k[0],
        fy=msg.k[4],
        cx=msg.k[2],
        cy=msg.k[5],
        distortion=tuple(d) if any(d) else (0.0,) * 5,
    )


def joint_state_to_msg(q: np.ndarray, qd: np.ndarray | None = None, stamp_s: float = 0.0) -> JointState:
    msg = JointState(name=list(UR5_JOINT_NAMES), position=[float(v) for v in q])
    msg.velocity = [float(v) for v in (qd if qd is not None else np.zeros(6))]
    msg.effort = []
    msg.header.stamp = time_to_msg(stamp_s)
    return msg


def ur5_positions_from_msg(msg: JointState) -> np.ndarray:
    """Positions in UR5_JOINT_NAMES order; ValueError if a joint is missing."""
    index = {n: i for i, n in enumerate(msg.name)}
    missing = [n for n in UR5_JOINT_NAMES if n not in index]
    if missing:
        raise ValueError(f"joint state lacks {missing}")
    return np.array([msg.position[index[n]] for n in UR5_JOINT_NAMES])


def transform_from_xyz_rpy(values: list[float]) -> np.ndarray:
    """A 6-list parameter [x, y, z, roll, pitch, yaw] (metres, radians) -> 4x4."""
    from mira_common.frames import make_transform, rotation_from_rpy

    if len(values) != 6 or not np.all(np.isfinite(values)):
        raise ValueError(f"expected [x, y, z, roll, pitch, yaw], got {values}")
    return make_transform(rotation_from_rpy(*values[3:]), values[:3])


def capture_set_to_msg(capture: CaptureSet):
    from mira_interfaces.msg import CaptureSet as CaptureSetMsg

    msg = CaptureSetMsg()
    msg.header.frame_id = capture.frame_id
    stamps = [float(s) if np.isfinite(s) else 0.0 for s in capture.stamps_s]
    msg.header.stamp = time_to_msg(stamps[-1] if stamps else 0.0)
    msg.images = [rgb_to_msg(img, s, "wrist_camera_optical") for img, s in zip(capture.images, stamps)]
    msg.camera_poses = [pose_to_msg(T) for T in capture.T_base_camera]
    msg.camera_info = intrinsics_to_camera_info(capture.intrinsics, frame_id="wrist_camera_optical")
    msg.joint_states = [joint_state_to_msg(q, stamp_s=s) for q, s in zip(capture.joint_positions, stamps)]
    return msg


def capture_set_from_msg(msg) -> CaptureSet:
    """Raises ValueError (readable) when the message is inconsistent."""
    if len(msg.images) != len(msg.camera_poses):
        raise ValueError(f"{len(msg.images)} images but {len(msg.camera_poses)} camera poses")
    poses = transforms_from_msgs(msg.camera_poses, "camera pose")
    joints = [ur5_positions_from_msg(js) for js in msg.joint_states] if msg.joint_states else []
    images = []
    for i, image_msg in enumerate(msg.images):
        try:
            images.append(image_from_msg(image_msg))
        except ValueError as err:
            raise ValueError(f"view {i}: {err}") from None
    return CaptureSet(
        images=images,
        T_base_camera=np.array(poses).reshape(-1, 4, 4),
        intrinsics=intrinsics_from_camera_info(msg.camera_info),
        joint_positions=np.array(joints).reshape(-1, 6) if joints else np.zeros((0, 6)),
        stamps_s=np.array([time_from_msg(m.header.stamp) for m in msg.images]),
        frame_id=msg.header.frame_id or "base_link",
    )
