"""The calibration directory a calibrated cell reads, outside any installed package.

    wrist_camera.yaml   intrinsics and distortion: the camera driver's camera_info_url
                        (the sim bridge's camera.camera_info_url) points here
    hand_eye.yaml       the capture node's T_flange_camera_xyz_rpy, a parameter file loaded on
                        top of the cell's (``stack real`` does when it exists)
    calibration.json    the report: errors, board pose, and per image the joints it was taken at
    images/             the board images, so that the solve can be rerun offline

Files a new calibration replaces are moved to ``previous/<UTC time>/`` first, never deleted.
"""

from __future__ import annotations

import datetime
import json
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import yaml

from mira_common.atomic_file import atomic_write
from mira_common.camera_info_file import write_camera_info_file
from mira_common.charuco_board import CharucoBoard
from mira_common.frames import rpy_from_rotation
from mira_perception.calibration.solve import CameraCalibration

CAMERA_INFO_FILE = "wrist_camera.yaml"
HAND_EYE_FILE = "hand_eye.yaml"
REPORT_FILE = "calibration.json"
IMAGES_DIR = "images"


def xyz_rpy(T: np.ndarray) -> list[float]:
    return [float(x) for x in (*T[:3, 3], *rpy_from_rotation(T[:3, :3]))]


def hand_eye_parameters(T_flange_camera: np.ndarray) -> dict:
    return {"capture_node": {"ros__parameters": {"T_flange_camera_xyz_rpy": xyz_rpy(T_flange_camera)}}}


def _keep_previous(directory: Path, stamp: str) -> list[Path]:
    names = [CAMERA_INFO_FILE, HAND_EYE_FILE, REPORT_FILE, IMAGES_DIR]
    present = [directory / name for name in names if (directory / name).exists()]
    if not present:
        return []
    previous = directory / "previous" / stamp
    previous.mkdir(parents=True, exist_ok=True)
    moved = []
    for path in present:
        os.replace(path, previous / path.name)
        moved.append(previous / path.name)
    return moved


def write_calibration(
    directory: Path,
    calibration: CameraCalibration,
    board: CharucoBoard,
    images: Sequence[np.ndarray],
    joint_positions: Sequence[np.ndarray],
    corners_seen: Sequence[int],
    camera_name: str = "wrist_camera",
) -> list[Path]:
    """Write the calibration (the old one kept under previous/); returns the files written."""
    now = datetime.datetime.now(datetime.UTC)
    _keep_previous(directory, now.strftime("%Y%m%dT%H%M%SZ"))
    directory.mkdir(parents=True, exist_ok=True)
    written = [write_camera_info_file(directory / CAMERA_INFO_FILE, calibration.intrinsics, camera_name)]
    with atomic_write(directory / HAND_EYE_FILE, "w") as f:
        f.write("# Written by calibrate_camera: the wrist camera's optical frame in tool0 (m, rad).\n")
        f.write(yaml.safe_dump(hand_eye_parameters(calibration.T_flange_camera), default_flow_style=None))
    written.append(directory / HAND_EYE_FILE)
    (directory / IMAGES_DIR).mkdir(exist_ok=True)
    views = []
    for i, (image, q, corners) in enumerate(zip(images, joint_positions, corners_seen)):
        name = f"{IMAGES_DIR}/board_{i:02d}.png"
        if not cv2.imwrite(str(directory / name), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write {directory / name}")
        views.append(
            {
                "image": name,
                "joint_positions": [float(x) for x in q],
                "corners_seen": int(corners),
                "used": i in calibration.used_view_indices,
            }
        )
    k = calibration.intrinsics
    report = {
        "written_utc": now.isoformat(timespec="seconds"),
        "board": {
            "squares_x": board.squares_x,
            "squares_y": board.squares_y,
            "square_m": board.square_m,
            "marker_m": board.marker_m,
            "dictionary": board.dictionary,
        },
        "intrinsics": {"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy},
        "distortion_plumb_bob": list(k.distortion),
        "T_flange_camera_xyz_rpy": xyz_rpy(calibration.T_flange_camera),
        "T_base_board": calibration.T_base_board.tolist(),
        "intrinsics_rms_px": calibration.intrinsics_rms_px,
        "hand_eye_rms_px": calibration.hand_eye_rms_px,
        "method_spread_mm": calibration.method_spread_m * 1e3,
        "method_spread_deg": float(np.degrees(calibration.method_spread_rad)),
        "images_used": calibration.views_used,
        "views_skipped": calibration.views_skipped,
        "views": views,
    }
    with atomic_write(directory / REPORT_FILE, "w") as f:
        f.write(json.dumps(report, indent=1))
    written += [directory / REPORT_FILE, directory / IMAGES_DIR]
    return written
