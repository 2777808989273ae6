"""Where the wrist camera looks at the board from during a calibration.

Hand-eye calibration needs the flange turned about different axes between views, and the
intrinsics need the board near the image's edges and at different depths. The viewpoints
spread over azimuth (golden-angle steps, then sorted so the arm sweeps round once), tilt from
the vertical, distance and roll about the optical axis, each looking at a point near the
board's centre so that the board lands off the image centre. A viewpoint is kept only if the
board's corners mostly project inside the image under the guessed camera model (ChArUco
corners are identified one by one, so a board cut by the image's edge still counts, and puts
corners where the lens distorts most).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mira_common.camera import CameraIntrinsics
from mira_common.charuco_board import CharucoBoard
from mira_common.frames import look_at_rotation, make_transform, rotation_z
from mira_common.ur5 import HOME_JOINT_POSITIONS, IKSolution, UR5Model

GOLDEN_ANGLE_RAD = np.pi * (3.0 - np.sqrt(5.0))


@dataclass(frozen=True)
class ViewpointSpread:
    distance_m: tuple[float, float] = (0.30, 0.42)  # camera to the board's centre
    tilt_rad: tuple[float, float] = (np.radians(10.0), np.radians(45.0))  # optical axis from straight down
    roll_rad: float = np.radians(45.0)  # about the optical axis, either way
    aim_offset_m: float = 0.15  # the look-at point wanders this far from the board's centre
    image_margin_px: float = 12.0
    min_corners_in_view: float = 0.5  # fraction of the board's corners inside the image


def calibration_viewpoints(
    board: CharucoBoard,
    T_base_board: np.ndarray,
    intrinsics: CameraIntrinsics,
    count: int,
    spread: ViewpointSpread = ViewpointSpread(),
) -> list[np.ndarray]:
    """``count`` camera poses (T_base_camera, optical frame) looking at a board lying face up."""
    corners = (T_base_board @ np.column_stack([board.corner_points_m(), np.ones(len(board.corner_points_m()))]).T).T
    w, h = board.size_m
    centre = (T_base_board @ np.array([w / 2.0, h / 2.0, 0.0, 1.0]))[:3]
    poses: list[tuple[float, np.ndarray]] = []
    i = 0
    while len(poses) < count:
        if i > 50 * count:
            raise ValueError(f"only {len(poses)} of {count} viewpoints see the whole board; move the camera model")
        f1, f2, f3 = ((i * c) % 1.0 for c in (0.6180339887, 0.7548776662, 0.5698402910))
        azimuth = (i * GOLDEN_ANGLE_RAD) % (2.0 * np.pi)
        tilt = spread.tilt_rad[0] + (spread.tilt_rad[1] - spread.tilt_rad[0]) * f1
        distance = spread.distance_m[0] + (spread.distance_m[1] - spread.distance_m[0]) * f2
        roll = spread.roll_rad * (2.0 * f3 - 1.0)
        i += 1
        direction = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)])
        aim = centre + spread.aim_offset_m * np.array([np.cos(3.0 * azimuth), np.sin(3.0 * azimuth), 0.0]) * f3
        eye = centre + distance * direction
        R = look_at_rotation(eye, aim, up_hint=(np.cos(azimuth), np.sin(azimuth), 0.0)) @ rotation_z(roll)
        T = make_transform(R, eye)
        points_camera = (np.linalg.inv(T) @ corners.T).T[:, :3]
        if np.any(points_camera[:, 2] <= 0.05):
            continue
        u, v = intrinsics.project(points_camera).T
        m = spread.image_margin_px
        inside = (u > m) & (u < intrinsics.width - m) & (v > m) & (v < intrinsics.height - m)
        if inside.mean() >= spread.min_corners_in_view:
            poses.append((azimuth, T))
    return [T for _, T in sorted(poses, key=lambda item: item[0])]


def joints_for_viewpoint(
    model: UR5Model,
    T_base_camera: np.ndarray,
    q_previous: np.ndarray,
    T_flange_camera: np.ndarray,
    link_check,
) -> tuple[np.ndarray | None, str]:
    """Joint positions that put the camera at ``T_base_camera`` near ``q_previous``, or None and why not.

    Rolling the camera as the sweep goes round winds the last wrist joint up: when the
    solution from the previous joints runs into its limit, the IK is seeded a turn back and
    from home. ``link_check(q)`` returns why a solution is refused ('' when it is fine)."""
    q_previous = np.asarray(q_previous, dtype=float)
    unwound = q_previous.copy()
    unwound[5] -= np.sign(unwound[5]) * 2.0 * np.pi
    reason = ""
    for seed in (q_previous, unwound, HOME_JOINT_POSITIONS):
        solution: IKSolution = model.solve_ik(T_base_camera, seed, T_flange_camera)
        reason = solution.message if not solution.success else link_check(solution.q)
        if not reason:
            return solution.q, ""
    return None, reason
