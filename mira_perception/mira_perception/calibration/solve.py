"""Intrinsics, lens distortion and the camera's mount on the flange, from posed board images.

Each view is a board detection and the flange pose the arm reported for it (FK of the joint
readings). The intrinsics come from OpenCV's ``calibrateCamera`` (each view its own board
pose); the mount from ``calibrateHandEye`` (five methods, whose spread is reported), refined
by least squares over the reprojection error of every corner of every view with the board
fixed in base_link: the model a calibrated cell relies on (FK x mount sees the board where it
is), so its residual says how well the result explains the images.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from mira_common.camera import CameraIntrinsics
from mira_common.charuco_board import BoardDetection, CharucoBoard
from mira_common.frames import invert_transform, make_transform, pose_error

MIN_CORNERS = 8  # fewer corners than this and a view's board pose is too weak to use
HAND_EYE_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}


class CalibrationFailed(ValueError):
    pass


@dataclass(frozen=True)
class CalibrationView:
    detection: BoardDetection
    T_base_flange: np.ndarray


@dataclass(frozen=True)
class CameraCalibration:
    intrinsics: CameraIntrinsics
    T_flange_camera: np.ndarray
    T_base_board: np.ndarray
    intrinsics_rms_px: float  # calibrateCamera's, each view with its own board pose
    hand_eye_rms_px: float  # every view through FK x T_flange_camera onto the one board pose
    method_spread_m: float  # farthest of OpenCV's hand-eye methods from the refined mount
    method_spread_rad: float
    views_used: int
    views_skipped: list[str] = field(default_factory=list)
    used_view_indices: list[int] = field(default_factory=list)  # into the views given


def _transform(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    return make_transform(cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3))[0], np.ravel(tvec))


def _perturbed(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``T`` moved by the twist ``xi`` (rotation vector, translation) in its own frame."""
    return T @ _transform(xi[:3], xi[3:])


def calibrate(views: Sequence[CalibrationView], board: CharucoBoard, width: int, height: int) -> CameraCalibration:
    """Raises CalibrationFailed when too few views see enough of the board."""
    corners_m = board.corner_points_m()
    used: list[CalibrationView] = []
    used_indices: list[int] = []
    skipped: list[str] = []
    for i, view in enumerate(views):
        if len(view.detection) < MIN_CORNERS:
            skipped.append(f"view {i}: {len(view.detection)} board corners (at least {MIN_CORNERS} needed)")
        else:
            used.append(view)
            used_indices.append(i)
    if len(used) < 3:
        raise CalibrationFailed(
            f"{len(used)} views see the board well enough; at least 3 are needed ({'; '.join(skipped)})"
        )
    object_points = [corners_m[v.detection.corner_ids].astype(np.float32) for v in used]
    image_points = [v.detection.corners_px.astype(np.float32) for v in used]
    # k3 stays 0: a few dozen views of a small board cannot tell it from k1 and k2.
    rms, K, D, rvecs, tvecs = cv2.calibrateCamera(
        object_points, image_points, (width, height), None, None, flags=cv2.CALIB_FIX_K3
    )
    D = np.ravel(D)[:5]
    T_camera_board = [_transform(r, t) for r, t in zip(rvecs, tvecs)]
    T_base_flange = [np.asarray(v.T_base_flange, dtype=np.float64) for v in used]

    candidates = {}
    for name, method in HAND_EYE_METHODS.items():
        R, t = cv2.calibrateHandEye(
            [T[:3, :3] for T in T_base_flange],
            [T[:3, 3] for T in T_base_flange],
            [T[:3, :3] for T in T_camera_board],
            [T[:3, 3] for T in T_camera_board],
            method=method,
        )
        if np.all(np.isfinite(R)) and np.all(np.isfinite(t)):
            candidates[name] = make_transform(R, np.ravel(t))
    if not candidates:
        raise CalibrationFailed("no hand-eye method found a mount: the views need rotations about different axes")
    X0 = candidates.get("park", next(iter(candidates.values())))
    Z0 = _mean_board_pose([Tf @ X0 @ Tc for Tf, Tc in zip(T_base_flange, T_camera_board)])

    # Parameters: the mount's and the board's twists, then fx, fy, cx, cy, k1, k2, p1, p2 (k3 stays 0).
    lens0 = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *D[:4]])

    def camera(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        fx, fy, cx, cy, k1, k2, p1, p2 = lens0 + params[12:]
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), np.array([k1, k2, p1, p2, 0.0])

    def residuals(params: np.ndarray) -> np.ndarray:
        X, Z = _perturbed(X0, params[:6]), _perturbed(Z0, params[6:12])
        K_, D_ = camera(params)
        out = []
        for view, Tf, pts in zip(used, T_base_flange, object_points):
            T = invert_transform(X) @ invert_transform(Tf) @ Z
            rvec = cv2.Rodrigues(T[:3, :3])[0]
            projected, _ = cv2.projectPoints(pts.astype(np.float64), rvec, T[:3, 3], K_, D_)
            out.append((projected.reshape(-1, 2) - view.detection.corners_px).ravel())
        return np.concatenate(out)

    params = _levenberg_marquardt(residuals, np.zeros(20))
    X, Z = _perturbed(X0, params[:6]), _perturbed(Z0, params[6:12])
    K, D = camera(params)
    intrinsics = CameraIntrinsics(
        width, height, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), tuple(float(c) for c in D)
    )
    r = residuals(params).reshape(-1, 2)
    spread = [pose_error(X, candidate) for candidate in candidates.values()]
    return CameraCalibration(
        intrinsics=intrinsics,
        T_flange_camera=X,
        T_base_board=Z,
        intrinsics_rms_px=float(rms),
        hand_eye_rms_px=float(np.sqrt(np.mean(np.sum(r * r, axis=1)))),
        method_spread_m=max(s[0] for s in spread),
        method_spread_rad=max(s[1] for s in spread),
        views_used=len(used),
        views_skipped=skipped,
        used_view_indices=used_indices,
    )


def _mean_board_pose(poses: list[np.ndarray]) -> np.ndarray:
    """Average of nearly equal poses: mean translation, rotation projected back onto SO(3)."""
    U, _, Vt = np.linalg.svd(sum(T[:3, :3] for T in poses))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return make_transform(R, np.mean([T[:3, 3] for T in poses], axis=0))


def _levenberg_marquardt(residuals, x0: np.ndarray, iterations: int = 50, step: float = 1e-6) -> np.ndarray:
    """Minimise |residuals(x)|^2 (numerical Jacobian; a dozen parameters, a few thousand residuals)."""
    x, lam = x0.astype(np.float64), 1e-3
    r = residuals(x)
    cost = float(r @ r)
    for _ in range(iterations):
        J = np.empty((len(r), len(x)))
        for j in range(len(x)):
            dx = np.zeros_like(x)
            dx[j] = step
            J[:, j] = (residuals(x + dx) - residuals(x - dx)) / (2.0 * step)
        A, g = J.T @ J, J.T @ r
        while True:
            delta = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), g)
            r_new = residuals(x + delta)
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                x, r, lam = x + delta, r_new, max(lam / 10.0, 1e-9)
                break
            lam *= 10.0
            if lam > 1e8:
                return x
        if cost - cost_new < 1e-12 * max(cost, 1e-12):
            break
        cost = cost_new
    return x


def intrinsics_error_px(estimate: CameraIntrinsics, truth: CameraIntrinsics) -> float:
    """Largest error of the focal lengths and the principal point, in pixels."""
    pairs = ((estimate.fx, truth.fx), (estimate.fy, truth.fy), (estimate.cx, truth.cx), (estimate.cy, truth.cy))
    return float(max(abs(a - b) for a, b in pairs))


def ray_mapping_error_px(estimate: CameraIntrinsics, truth: CameraIntrinsics, grid: int = 17) -> float:
    """Largest distance, over a grid of pixels across the image, between where ``truth`` and
    ``estimate`` put the same ray (focal lengths, centre and distortion in one figure)."""
    u, v = np.meshgrid(np.linspace(0, truth.width - 1, grid), np.linspace(0, truth.height - 1, grid))
    pixels = np.column_stack([u.ravel(), v.ravel()]).reshape(-1, 1, 2)
    rays = cv2.undistortPoints(pixels, truth.K, np.asarray(truth.distortion)).reshape(-1, 2)
    projected = estimate.project(np.column_stack([rays, np.ones(len(rays))]))
    return float(np.linalg.norm(projected - pixels.reshape(-1, 2), axis=1).max())
