"""A capture set: posed wrist-camera images of one scene, the input of the NeRF fit.

On disk (a directory): ``view_000.png`` ... (RGB images, PNG) and ``capture.json`` with the
intrinsics, the frame id, and per view the image file, ``T_base_camera`` (4x4, row-major,
metres; optical frame x right / y down / z forward), the measured joint positions
(radians, UR5 joint order) and the image stamp (seconds).
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from mira_common.camera import CameraIntrinsics

FORMAT_VERSION = 1


@dataclass
class CaptureSet:
    images: list[np.ndarray]  # (H, W, 3) uint8 RGB
    T_base_camera: np.ndarray  # (N, 4, 4)
    intrinsics: CameraIntrinsics
    joint_positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))  # (N, 6)
    stamps_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,)
    frame_id: str = "base_link"

    def __post_init__(self) -> None:
        self.T_base_camera = np.asarray(self.T_base_camera, dtype=float).reshape(-1, 4, 4)
        n = len(self.images)
        if len(self.T_base_camera) != n:
            raise ValueError(f"{n} images but {len(self.T_base_camera)} camera poses")
        if len(self.joint_positions) == 0:
            self.joint_positions = np.full((n, 6), np.nan)
        if len(self.stamps_s) == 0:
            self.stamps_s = np.full(n, np.nan)
        self.joint_positions = np.asarray(self.joint_positions, dtype=float).reshape(n, 6)
        self.stamps_s = np.asarray(self.stamps_s, dtype=float).reshape(n)

    def __len__(self) -> int:
        return len(self.images)

    def validate(self) -> None:
        """Raise ValueError with a readable reason if the set cannot be used for a fit."""
        if len(self) == 0:
            raise ValueError("capture set is empty")
        if self.intrinsics.is_distorted:
            raise ValueError("a capture set holds pinhole images: undistort them (mira_common.camera.undistort_image)")
        size = (self.intrinsics.height, self.intrinsics.width, 3)
        for i, image in enumerate(self.images):
            if image.shape != size or image.dtype != np.uint8:
                raise ValueError(f"view {i}: image {image.shape} {image.dtype} does not match intrinsics {size} uint8")
        if not np.all(np.isfinite(self.T_base_camera)):
            bad = sorted({int(i) for i in np.argwhere(~np.isfinite(self.T_base_camera))[:, 0]})
            raise ValueError(f"camera poses of views {bad} are not finite")
        R = self.T_base_camera[:, :3, :3]
        ortho_err = np.abs(R @ np.transpose(R, (0, 2, 1)) - np.eye(3)).max(axis=(1, 2))
        if np.any(ortho_err > 1e-4):
            raise ValueError(f"camera poses of views {np.flatnonzero(ortho_err > 1e-4).tolist()} are not rigid")

    def save(self, directory: Path | str) -> Path:
        """Write atomically: a half-written set never appears under ``directory``."""
        directory = Path(directory)
        directory.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", dir=directory.parent))
        views = []
        for i, image in enumerate(self.images):
            name = f"view_{i:03d}.png"
            cv2.imwrite(str(tmp / name), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
            views.append(
                {
                    "image": name,
                    "T_base_camera": self.T_base_camera[i].tolist(),
                    "joint_positions": self.joint_positions[i].tolist(),
                    "stamp_s": float(self.stamps_s[i]),
                }
            )
        k = self.intrinsics
        meta = {
            "format_version": FORMAT_VERSION,
            "frame_id": self.frame_id,
            "intrinsics": {"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy},
            "views": views,
        }
        (tmp / "capture.json").write_text(json.dumps(meta, indent=1, allow_nan=True))
        if directory.exists():
            old = directory.with_name(f".{directory.name}.old")
            os.replace(directory, old)
            os.replace(tmp, directory)
            for f in old.iterdir():
                f.unlink()
            old.rmdir()
        else:
            os.replace(tmp, directory)
        return directory

    @classmethod
    def load(cls, directory: Path | str) -> CaptureSet:
        directory = Path(directory)
        meta = json.loads((directory / "capture.json").read_text())
        if meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{directory}: unsupported capture format {meta.get('format_version')}")
        images = []
        for view in meta["views"]:
            bgr = cv2.imread(str(directory / view["image"]), cv2.IMREAD_COLOR)
            if bgr is None:
                raise ValueError(f"{directory}: cannot read {view['image']}")
            images.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        views = meta["views"]
        return cls(
            images=images,
            T_base_camera=np.array([v["T_base_camera"] for v in views]).reshape(-1, 4, 4),
            intrinsics=CameraIntrinsics(**meta["intrinsics"]),
            joint_positions=np.array([v["joint_positions"] for v in views]).reshape(-1, 6),
            stamps_s=np.array([v["stamp_s"] for v in views]),
            frame_id=meta["frame_id"],
        )
