"""The simulated robot's URDF: example-robot-data's UR5 plus a suction cup and a wrist camera.

The six arm joints and every link up to ``tool0`` are the file UR5Model reads, untouched, so
the pybullet arm and the Pinocchio model share one kinematic chain (unless the sim is given an
arm of its own kinematics, to test a cell's calibration against). Added links hang off
``tool0`` with fixed joints and carry small inertials (pybullet gives a link without one 1 kg).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mira_common.cell_geometry import SUCTION_CUP_LENGTH_M, SUCTION_CUP_RADIUS_M
from mira_common.frames import rpy_from_rotation, translation
from mira_common.ur5 import example_robot_data_dir, ur5_urdf_path
from mira_common.ur_kinematics import JOINT_ORIGINS, NOMINAL_UR5, calibrated_urdf

CUP_LINK = "suction_cup"
TIP_LINK = "suction_tip"
CAMERA_BODY_LINK = "wrist_camera"
CAMERA_OPTICAL_LINK = "wrist_camera_optical"

CAMERA_BOX_SIZE_M = (0.06, 0.03, 0.03)  # housing, drawn behind the optical centre


# An arm whose factory calibration differs from the nominal UR5 as real ones do (a few millimetres,
# about a tenth of a degree per joint): for the kinematics tests and bench/kinematics.py.
_ARM_OFFSETS = {
    "shoulder": (0.0, 0.0, 0.002, 0.001, 0.0, 0.0),
    "upper_arm": (0.0, 0.0, 0.0, 0.0015, 0.0, 0.001),
    "forearm": (-0.003, 0.0, 0.0, 0.0, 0.001, 0.0),
    "wrist_1": (0.002, 0.0, -0.001, 0.0, 0.0, -0.001),
    "wrist_2": (0.0, 0.001, 0.0, 0.0015, 0.0, 0.0),
    "wrist_3": (0.0, -0.001, 0.0, 0.0, 0.0, 0.001),
}
OFFSET_ARM_KINEMATICS = {n: tuple(a + b for a, b in zip(NOMINAL_UR5[n], _ARM_OFFSETS[n])) for n in JOINT_ORIGINS}


@dataclass(frozen=True)
class RobotDescription:
    urdf_path: Path
    cup_link: str = CUP_LINK
    tip_link: str = TIP_LINK
    camera_optical_link: str = CAMERA_OPTICAL_LINK


def _origin(T: np.ndarray) -> str:
    r, p, y = rpy_from_rotation(T[:3, :3])
    x, yy, z = T[:3, 3]
    return f'<origin xyz="{x:.9f} {yy:.9f} {z:.9f}" rpy="{r:.9f} {p:.9f} {y:.9f}"/>'


def _inertial(mass_kg: float, inertia: float) -> str:
    return (
        f'<inertial><mass value="{mass_kg}"/><origin xyz="0 0 0" rpy="0 0 0"/>'
        f'<inertia ixx="{inertia}" ixy="0" ixz="0" iyy="{inertia}" iyz="0" izz="{inertia}"/></inertial>'
    )


def _fixed_joint(name: str, child: str, T_tool0_child: np.ndarray) -> str:
    return (
        f'<joint name="{name}" type="fixed"><parent link="tool0"/><child link="{child}"/>'
        f"{_origin(T_tool0_child)}</joint>"
    )


def tool_links_xml(T_flange_tip: np.ndarray, T_flange_camera: np.ndarray) -> str:
    """URDF text of the suction cup (a colliding cylinder ending at the tip frame), the tip frame,
    and the camera (a visual-only housing plus its optical frame)."""
    length, radius = SUCTION_CUP_LENGTH_M, SUCTION_CUP_RADIUS_M
    T_cup = T_flange_tip @ translation((0.0, 0.0, -length / 2.0))  # cylinder centred on its axis
    cylinder = f'<geometry><cylinder length="{length}" radius="{radius}"/></geometry>'
    box = '<geometry><box size="{} {} {}"/></geometry>'.format(*CAMERA_BOX_SIZE_M)
    housing_origin = f'<origin xyz="0 0 {-CAMERA_BOX_SIZE_M[2] / 2 - 0.005}" rpy="0 0 0"/>'
    return "\n".join(
        [
            f'<link name="{CUP_LINK}">{_inertial(0.05, 1e-5)}'
            f'<visual><origin xyz="0 0 0" rpy="0 0 0"/>{cylinder}'
            '<material name="cup_grey"><color rgba="0.25 0.25 0.28 1"/></material></visual>'
            f'<collision><origin xyz="0 0 0" rpy="0 0 0"/>{cylinder}</collision></link>',
            _fixed_joint("tool0-suction_cup_joint", CUP_LINK, T_cup),
            f'<link name="{TIP_LINK}">{_inertial(0.001, 1e-7)}</link>',
            _fixed_joint("tool0-suction_tip_joint", TIP_LINK, T_flange_tip),
            f'<link name="{CAMERA_BODY_LINK}">{_inertial(0.05, 1e-5)}'
            f'<visual>{housing_origin}{box}<material name="camera_black"><color rgba="0.1 0.1 0.1 1"/></material>'
            "</visual></link>",
            _fixed_joint("tool0-wrist_camera_joint", CAMERA_BODY_LINK, T_flange_camera),
            f'<link name="{CAMERA_OPTICAL_LINK}">{_inertial(0.001, 1e-7)}</link>',
            _fixed_joint("tool0-wrist_camera_optical_joint", CAMERA_OPTICAL_LINK, T_flange_camera),
        ]
    )


def write_cell_robot_urdf(
    T_flange_tip: np.ndarray,
    T_flange_camera: np.ndarray,
    directory: Path | None = None,
    kinematics: dict[str, tuple[float, ...]] | None = None,
) -> RobotDescription:
    """Write the UR5 + tool URDF (mesh paths made absolute) and return where it is; ``kinematics``
    (a ur_calibration's, mira_common.ur_kinematics) makes it an arm that differs from the nominal one."""
    text = ur5_urdf_path().read_text()
    if kinematics is not None:
        text = calibrated_urdf(text, kinematics)
    text = text.replace("package://example-robot-data/", f"{example_robot_data_dir()}/")
    closing = text.rindex("</robot>")
    text = text[:closing] + tool_links_xml(T_flange_tip, T_flange_camera) + "\n" + text[closing:]
    directory = Path(directory) if directory else Path(tempfile.mkdtemp(prefix="mira_sim_robot_"))
    path = directory / "ur5_suction_camera.urdf"
    path.write_text(text)
    return RobotDescription(urdf_path=path)
