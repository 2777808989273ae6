"""A UR5's own kinematics: the calibration ``ur_calibration`` reads from its controller.

Every UR arm leaves the factory with measured joint offsets that differ from the nominal model
by millimetres and tenths of a degree. ``ur_calibration`` (Universal Robots' ROS 2 driver)
writes them as a YAML file, ``kinematics: {shoulder, upper_arm, forearm, wrist_1, wrist_2,
wrist_3}`` with each joint's origin as x, y, z, roll, pitch, yaw in ur_description's frames
(each joint turns about its own z; the chain starts at base_link turned half a turn about z).

The cell's model is example-robot-data's URDF, whose link frames differ from ur_description's
by a constant transform per link (``_LINK_CORRECTIONS``, from the two nominal chains, which agree
at the flange for every joint position). A calibration is carried over joint by joint, so the
URDF keeps its links, meshes and axes and only its six joint origins change.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import yaml

from mira_common.frames import invert_transform, make_transform, rotation_from_rpy, rotation_z, rpy_from_rotation
from mira_common.ur5 import UR5_JOINT_NAMES

JOINT_ORIGINS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
# ur_description's config/ur5/default_kinematics.yaml: x, y, z (m), roll, pitch, yaw (rad).
NOMINAL_UR5: dict[str, tuple[float, ...]] = {
    "shoulder": (0.0, 0.0, 0.089159, 0.0, 0.0, 0.0),
    "upper_arm": (0.0, 0.0, 0.0, np.pi / 2, 0.0, 0.0),
    "forearm": (-0.425, 0.0, 0.0, 0.0, 0.0, 0.0),
    "wrist_1": (-0.39225, 0.0, 0.10915, 0.0, 0.0, 0.0),
    "wrist_2": (0.0, -0.09465, 0.0, np.pi / 2, 0.0, 0.0),
    "wrist_3": (0.0, 0.0823, 0.0, np.pi / 2, np.pi, np.pi),
}
_BASE_INERTIA = make_transform(rotation_z(np.pi), np.zeros(3))  # base_link -> base_link_inertia


def _transform(values: tuple[float, ...]) -> np.ndarray:
    x, y, z, roll, pitch, yaw = values
    return make_transform(rotation_from_rpy(roll, pitch, yaw), (x, y, z))


def load_ur_calibration(path: Path | str) -> dict[str, tuple[float, ...]]:
    """The ``kinematics`` of a ur_calibration file; ValueError naming the file and what is wrong."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
        kinematics = doc["kinematics"]
        out = {}
        for name in JOINT_ORIGINS:
            entry = kinematics[name]
            values = tuple(float(entry[key]) for key in ("x", "y", "z", "roll", "pitch", "yaw"))
            if not np.all(np.isfinite(values)):
                raise ValueError(f"{name} is not finite")
            out[name] = values
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: not a UR kinematics calibration ({type(exc).__name__}: {exc})") from None
    for name, values in out.items():  # a real arm is within millimetres of the nominal one
        offset_m = np.linalg.norm(np.subtract(values[:3], NOMINAL_UR5[name][:3]))
        if offset_m > 0.05:
            raise ValueError(f"{path}: {name} is {offset_m * 1e3:.0f} mm from a UR5's: is this a UR5's calibration?")
    return out


def write_ur_calibration(path: Path | str, kinematics: dict[str, tuple[float, ...]], hash_: str = "") -> Path:
    """``kinematics`` as ur_calibration writes it (for a simulated arm of known kinematics)."""
    keys = ("x", "y", "z", "roll", "pitch", "yaw")
    doc = {"kinematics": {name: dict(zip(keys, map(float, kinematics[name]))) for name in JOINT_ORIGINS}}
    doc["kinematics"]["hash"] = hash_ or "calib_mira_sim"
    path = Path(path)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _urdf_joint_origins(root: ET.Element) -> dict[str, ET.Element]:
    joints = {j.get("name"): j for j in root.findall("joint")}  # not the transmissions' joint elements
    return {name: joints[name].find("origin") for name in UR5_JOINT_NAMES}


def _origin_transform(origin: ET.Element) -> np.ndarray:
    xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
    return _transform((*xyz, *rpy))


def _link_frames(joint_origins: list[np.ndarray], start: np.ndarray) -> list[np.ndarray]:
    """The chain's link frames at zero joint positions, from the base joint's parent on."""
    frames = [start]
    for origin in joint_origins:
        frames.append(frames[-1] @ origin)
    return frames


def calibrated_urdf(urdf_text: str, kinematics: dict[str, tuple[float, ...]]) -> str:
    """``urdf_text`` (example-robot-data's UR5) with its six joint origins those of ``kinematics``."""
    root = ET.fromstring(urdf_text)
    origins = _urdf_joint_origins(root)
    urdf_frames = _link_frames([_origin_transform(origins[j]) for j in UR5_JOINT_NAMES], np.eye(4))
    nominal_frames = _link_frames([_transform(NOMINAL_UR5[n]) for n in JOINT_ORIGINS], _BASE_INERTIA)
    corrections = [invert_transform(a) @ b for a, b in zip(nominal_frames, urdf_frames)]
    for k, (joint, name) in enumerate(zip(UR5_JOINT_NAMES, JOINT_ORIGINS)):
        origin = invert_transform(corrections[k]) @ _transform(kinematics[name]) @ corrections[k + 1]
        roll, pitch, yaw = rpy_from_rotation(origin[:3, :3])
        origins[joint].set("xyz", " ".join(f"{v:.12g}" for v in origin[:3, 3]))
        origins[joint].set("rpy", f"{roll:.12g} {pitch:.12g} {yaw:.12g}")
    return ET.tostring(root, encoding="unicode")
