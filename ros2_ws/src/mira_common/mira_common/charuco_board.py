"""The ChArUco calibration board (printed for a real cell, a texture in the sim cell) and its detection.

Board frame (OpenCV's): origin at the board's outer corner that is the image's top left in
``image``, x along the rows of squares, y along the columns, z into the board (away from a
viewer who sees it as in ``image``). A board lying face up on the table has z pointing down.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from mira_common.frames import make_transform, rotation_x, rotation_z


@dataclass(frozen=True)
class CharucoBoard:
    squares_x: int = 7
    squares_y: int = 5
    square_m: float = 0.04
    marker_m: float = 0.03
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise ValueError(f"a ChArUco board needs at least 3 x 3 squares, got {self.squares_x} x {self.squares_y}")
        if not 0.0 < self.marker_m < self.square_m:
            raise ValueError(f"need 0 < marker_m < square_m, got marker_m={self.marker_m} square_m={self.square_m}")
        if not hasattr(cv2.aruco, self.dictionary):
            raise ValueError(f"unknown ArUco dictionary {self.dictionary!r}")

    @property
    def size_m(self) -> tuple[float, float]:
        """(along x, along y)."""
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    def face_up_pose(self, centre_xyz: tuple[float, float, float], yaw_rad: float = 0.0) -> np.ndarray:
        """T_base_board of the board lying face up with its surface's centre at ``centre_xyz`` and
        its x axis ``yaw_rad`` from base x (its z then points down)."""
        R = rotation_z(yaw_rad) @ rotation_x(np.pi)
        w, h = self.size_m
        return make_transform(R, np.asarray(centre_xyz, dtype=float) - R @ np.array([w / 2.0, h / 2.0, 0.0]))

    def opencv(self) -> cv2.aruco.CharucoBoard:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m, self.marker_m, dictionary)

    def corner_points_m(self) -> np.ndarray:
        """(N, 3) inner chessboard corners in the board frame, indexed by ChArUco corner id."""
        return np.asarray(self.opencv().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)

    def image(self, px_per_square: int = 200) -> np.ndarray:
        """The printable board, (squares_y * px, squares_x * px) uint8 grey, no margin: its edges are the board's."""
        size = (self.squares_x * px_per_square, self.squares_y * px_per_square)
        return self.opencv().generateImage(size, marginSize=0, borderBits=1)


@dataclass(frozen=True)
class BoardDetection:
    corner_ids: np.ndarray  # (N,) int ChArUco corner ids
    corners_px: np.ndarray  # (N, 2) float (u, v), sub-pixel

    def __len__(self) -> int:
        return len(self.corner_ids)


def detect_board(image_rgb: np.ndarray, board: CharucoBoard) -> BoardDetection:
    """The board's inner corners seen in an RGB (or grey) image; empty when it is not in view."""
    grey = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2GRAY) if image_rgb.ndim == 3 else image_rgb
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board.opencv()).detectBoard(grey)
    if ids is None or len(ids) == 0:
        return BoardDetection(np.zeros(0, dtype=int), np.zeros((0, 2)))
    return BoardDetection(ids.reshape(-1).astype(int), corners.reshape(-1, 2).astype(np.float64))
