"""Camera intrinsics shared by the bridge, the capture node, the calibration and the NeRF.

Pixel convention: pixel (u, v) is column u, row v, and its centre is the continuous image
point (u, v); a camera-frame point (x, y, z) (optical frame: x right, y down, z forward)
lands at (fx x' + cx, fy y' + cy), where (x', y') is (x / z, y / z) through the lens
distortion: ROS's ``plumb_bob`` model (OpenCV's k1, k2, p1, p2, k3), zero for a pinhole.
The NeRF and the renders take pinhole images: the capture node undistorts what a distorting
lens gives (``undistort_image``) before anything downstream sees it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraIntrinsics:
    width: int = 640
    height: int = 480
    fx: float = 450.0
    fy: float = 450.0
    cx: float = 320.0
    cy: float = 240.0
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)  # plumb_bob: k1, k2, p1, p2, k3

    def __post_init__(self) -> None:
        values = (self.width, self.height, self.fx, self.fy, self.cx, self.cy, *self.distortion)
        if not all(np.isfinite(v) for v in values) or self.width <= 0 or self.height <= 0:
            raise ValueError(f"invalid intrinsics {self}")
        if len(self.distortion) != 5:
            raise ValueError(f"plumb_bob distortion has 5 coefficients (k1, k2, p1, p2, k3), got {self.distortion}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx} fy={self.fy}")

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def is_distorted(self) -> bool:
        return any(c != 0.0 for c in self.distortion)

    def pinhole(self) -> CameraIntrinsics:
        """The same camera without its lens distortion (what ``undistort_image`` gives images of)."""
        return CameraIntrinsics(self.width, self.height, self.fx, self.fy, self.cx, self.cy)

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """(N, 3) points in the optical frame -> (N, 2) pixel coordinates (u, v), through the distortion."""
        p = np.atleast_2d(np.asarray(points_camera, dtype=float))
        x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
        if self.is_distorted:
            k1, k2, p1, p2, k3 = self.distortion
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            x, y = (
                x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
            )
        return np.column_stack([self.fx * x + self.cx, self.fy * y + self.cy])

    def scaled(self, factor: float) -> CameraIntrinsics:
        """Intrinsics of the image resized by ``factor`` (area resampling keeps pixel centres
        at (u + 0.5) / factor - 0.5 of the original)."""
        return CameraIntrinsics(
            width=round(self.width * factor),
            height=round(self.height * factor),
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=(self.cx + 0.5) * factor - 0.5,
            cy=(self.cy + 0.5) * factor - 0.5,
            distortion=self.distortion,
        )


def undistort_image(image: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """The image ``intrinsics.pinhole()`` would have taken (same size, K and pixel convention),
    sampled bilinearly from one taken through ``intrinsics``' distortion; unchanged when there is none."""
    if not intrinsics.is_distorted:
        return image
    import cv2  # only cameras with a distortion model need OpenCV here

    return cv2.undistort(image, intrinsics.K, np.asarray(intrinsics.distortion, dtype=np.float64))
