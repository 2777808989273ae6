"""Camera intrinsics as the camera-info YAML a ROS camera driver's ``camera_info_url`` points at
(camera_calibration_parsers' format: ``camera_matrix``, ``distortion_model: plumb_bob``, ...)."""

from __future__ import annotations

from pathlib import Path
from urllib.parse import unquote, urlparse

import yaml

from mira_common.atomic_file import atomic_write
from mira_common.camera import CameraIntrinsics


def camera_info_path(url: str) -> Path:
    """A ``file://`` URL (as camera drivers take) or a plain path."""
    parsed = urlparse(url)
    if parsed.scheme == "file":
        return Path(unquote(parsed.path))
    if parsed.scheme:
        raise ValueError(f"camera_info_url {url!r}: only file:// URLs and paths are supported")
    return Path(url)


def camera_info_yaml(intrinsics: CameraIntrinsics, camera_name: str) -> str:
    k = intrinsics

    def matrix(rows: int, cols: int, data: list[float]) -> dict:
        return {"rows": rows, "cols": cols, "data": [float(x) for x in data]}

    document = {
        "image_width": k.width,
        "image_height": k.height,
        "camera_name": camera_name,
        "camera_matrix": matrix(3, 3, [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0]),
        "distortion_model": "plumb_bob",
        "distortion_coefficients": matrix(1, 5, list(k.distortion)),
        "rectification_matrix": matrix(3, 3, [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
        "projection_matrix": matrix(3, 4, [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0]),
    }
    return yaml.safe_dump(document, sort_keys=False, default_flow_style=None)


def write_camera_info_file(path: Path, intrinsics: CameraIntrinsics, camera_name: str) -> Path:
    with atomic_write(path) as f:
        f.write(camera_info_yaml(intrinsics, camera_name).encode())
    return path


def read_camera_info_file(url: str) -> CameraIntrinsics:
    """Raises ValueError (with the file named) for a file that is not a plumb_bob camera-info YAML."""
    path = camera_info_path(url)
    try:
        doc = yaml.safe_load(path.read_text())
        K = [float(x) for x in doc["camera_matrix"]["data"]]
        model = doc.get("distortion_model", "plumb_bob")
        D = [float(x) for x in doc.get("distortion_coefficients", {}).get("data", [0.0] * 5)]
        if model != "plumb_bob" and any(D):
            raise ValueError(f"distortion model {model!r} is not supported (plumb_bob is)")
        D = (D + [0.0] * 5)[:5] if len(D) <= 5 else D
        return CameraIntrinsics(int(doc["image_width"]), int(doc["image_height"]), K[0], K[4], K[2], K[5], tuple(D))
    except (OSError, yaml.YAMLError, KeyError, IndexError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: not a camera-info file: {exc}") from None
