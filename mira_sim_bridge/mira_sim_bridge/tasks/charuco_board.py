"""charuco-board: the calibration board lying on the table, where the capture circle looks.

Not a manipulation task: the simulated counterpart of the board a real cell calibrates its
camera and hand-eye transform with. ``T_BASE_BOARD`` is the truth the calibration tests and
``bench/calibration.py`` compare against; the cell's parameters give the calibration only a
rough guess of it.
"""

from __future__ import annotations

import numpy as np

from mira_common.charuco_board import CharucoBoard
from mira_sim_bridge.objects import create_textured_box
from mira_sim_bridge.tasks.base import OraclePoses, Task, TaskEvaluation

BOARD = CharucoBoard()
BOARD_CENTRE_M = (0.50, 0.0)  # on the table, base_link x, y
BOARD_THICKNESS_M = 0.003
_WIDTH_M, _HEIGHT_M = BOARD.size_m
# Face up, the board's x along base x; create_textured_box puts the printed image's top-left
# corner (the board's origin) at the box's -x, +y corner, where face_up_pose puts it.
T_BASE_BOARD = BOARD.face_up_pose((*BOARD_CENTRE_M, BOARD_THICKNESS_M))

# A wrist camera and arm that are not trivially clean (sim_bridge parameters), for the calibration
# tests and bench/calibration.py: a lens with barrel distortion, intrinsics and a mount off the
# nominal ones, image noise and joint-reading noise.
NOISY_CAMERA_PARAMETERS: dict[str, object] = {
    "camera.fx": 452.0,
    "camera.fy": 449.0,
    "camera.cx": 322.5,
    "camera.cy": 238.0,
    "camera.distortion": [-0.12, 0.05, 0.001, -0.0005, 0.0],
    "camera.noise_std": 2.0,
    "camera.T_flange_camera_xyz_rpy": [0.002, -0.098, 0.004, 0.01, -0.02, 0.03],
    "joint_state_noise_rad": 1e-5,
}
# A starting guess of that mount 49 mm and 7.6 deg off, as a hand measurement might be.
MOUNT_GUESS_XYZ_RPY = [0.03, -0.13, -0.02, 0.06, 0.05, -0.07]


class CharucoBoardScene(Task):
    name = "charuco-board"
    needs_solvable_layout = False

    def build(self, client_id: int, rng: np.random.Generator, distribution: str) -> list[str]:
        del rng, distribution  # the board is fixed by design
        x, y = BOARD_CENTRE_M
        body = create_textured_box(
            client_id,
            (x - _WIDTH_M / 2.0, y - _HEIGHT_M / 2.0, 0.0),
            (x + _WIDTH_M / 2.0, y + _HEIGHT_M / 2.0, BOARD_THICKNESS_M),
            np.repeat(BOARD.image(px_per_square=160)[:, :, None], 3, axis=2),
            "mira_charuco_board",
        )
        self.add_object("charuco_board", body, movable=False)
        return ["charuco_board"]

    def evaluate(self, client_id: int) -> TaskEvaluation:
        return TaskEvaluation(False, 0.0, 0.0, 0.0, 0.0, "charuco-board has no goal to reach")

    def oracle(self, client_id: int) -> OraclePoses:
        raise ValueError("charuco-board has no pick-and-place")
