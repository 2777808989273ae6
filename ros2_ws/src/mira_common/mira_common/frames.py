"""Rigid transforms and rotations as plain NumPy arrays.

Conventions: a transform ``T_a_b`` is a 4x4 homogeneous matrix mapping points in frame b
to frame a (``p_a = T_a_b @ p_b``); lengths in metres, angles in radians; quaternions are
``(x, y, z, w)`` as in ROS and pybullet; roll/pitch/yaw means ``R = Rz(yaw) Ry(pitch) Rx(roll)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def make_transform(R: ArrayLike, t: ArrayLike) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(t, dtype=float)
    return T


def translation(t: ArrayLike) -> np.ndarray:
    return make_transform(np.eye(3), t)


def invert_transform(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    return make_transform(R.T, -R.T @ t)


def rotation_about_axis(axis: ArrayLike, angle_rad: float) -> np.ndarray:
    """Rodrigues' formula; ``axis`` need not be normalised."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1.0 - np.cos(angle_rad)) * (K @ K)


def rotation_x(angle_rad: float) -> np.ndarray:
    return rotation_about_axis((1.0, 0.0, 0.0), angle_rad)


def rotation_y(angle_rad: float) -> np.ndarray:
    return rotation_about_axis((0.0, 1.0, 0.0), angle_rad)


def rotation_z(angle_rad: float) -> np.ndarray:
    return rotation_about_axis((0.0, 0.0, 1.0), angle_rad)


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    return rotation_z(yaw) @ rotation_y(pitch) @ rotation_x(roll)


def rpy_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    if abs(R[2, 0]) < 1.0 - 1e-9:
        roll = float(np.arctan2(R[2, 1], R[2, 2]))
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    else:  # gimbal lock: put everything into yaw
        roll = 0.0
        yaw = float(np.arctan2(-R[0, 1], R[1, 1]))
    return roll, pitch, yaw


def quat_xyzw_from_rotation(R: np.ndarray) -> np.ndarray:
    """Shepperd's method; returns a unit quaternion with w >= 0."""
    m = np.asarray(R, dtype=float)
    tr = np.trace(m)
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def rotation_from_quat_xyzw(q: ArrayLike) -> np.ndarray:
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def transform_from_pos_quat(position: ArrayLike, quat_xyzw: ArrayLike) -> np.ndarray:
    return make_transform(rotation_from_quat_xyzw(quat_xyzw), position)


def pos_quat_from_transform(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return T[:3, 3].copy(), quat_xyzw_from_rotation(T[:3, :3])


def rotation_angle(R: np.ndarray) -> float:
    """Angle of a rotation matrix, in [0, pi]."""
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def tilt_and_twist(R: np.ndarray) -> tuple[float, float]:
    """Swing-twist split of a rotation about its frame's z axis, in radians: the tilt (the angle
    its z axis is turned away from z, in [0, pi]) and the twist about z (in (-pi, pi]), so that a
    part's error can be told apart into what a slot's floor levels and what only its walls turn."""
    tilt = float(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))
    return tilt, float(np.arctan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1]))


def carried_pose(T_base_tip_pick: np.ndarray, T_base_tip_place: np.ndarray, T_base_part: np.ndarray) -> np.ndarray:
    """Where a part at ``T_base_part``, held rigidly by a tip at the pick pose, ends with the tip at the place pose."""
    return T_base_tip_place @ invert_transform(T_base_tip_pick) @ T_base_part


def rotated_about_point(T: np.ndarray, R: np.ndarray, point: np.ndarray) -> np.ndarray:
    """``T`` turned by the base-frame rotation ``R`` about the base-frame ``point``."""
    about = translation(point)
    return about @ make_transform(R, np.zeros(3)) @ invert_transform(about) @ T


def pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(position error in metres, rotation error in radians) between two poses."""
    return float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])), rotation_angle(T_a[:3, :3].T @ T_b[:3, :3])


def look_at_rotation(eye: ArrayLike, target: ArrayLike, up_hint: ArrayLike = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Rotation of an optical frame (x right, y down, z forward) at ``eye`` looking at ``target``.

    The image's "up" (-y) is the projection of ``up_hint`` onto the image plane.
    """
    z = np.asarray(target, dtype=float) - np.asarray(eye, dtype=float)
    z /= np.linalg.norm(z)
    up = np.asarray(up_hint, dtype=float)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking along the hint: any perpendicular will do
        x = np.cross(z, (1.0, 0.0, 0.0) if abs(z[0]) < 0.9 else (0.0, 1.0, 0.0))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])
