"""A UR5's own kinematics (ur_calibration's file) carried into the cell's model."""

from __future__ import annotations

import numpy as np
import pytest

from mira_common.frames import make_transform, rotation_from_rpy, rotation_z
from mira_common.ur5 import UR5Model, ur5_urdf_path
from mira_common.ur_kinematics import (
    JOINT_ORIGINS,
    NOMINAL_UR5,
    calibrated_urdf,
    load_ur_calibration,
    write_ur_calibration,
)

# A real arm's kind of offsets: millimetres and hundredths of a radian off the nominal model.
PERTURBATION = {
    "shoulder": (0.0002, -0.0001, 0.0021, 0.0004, -0.0003, 0.0),
    "upper_arm": (0.0001, 0.0, 0.0, 0.0012, 0.0, 0.0007),
    "forearm": (-0.0031, 0.0002, 0.0001, 0.0, 0.0009, 0.001),
    "wrist_1": (0.0024, 0.0003, -0.0012, 0.0002, 0.0, -0.0008),
    "wrist_2": (0.0, 0.0011, 0.0004, 0.0015, 0.0002, 0.0),
    "wrist_3": (0.0002, -0.0009, 0.0, 0.0, 0.0006, 0.0011),
}


def perturbed() -> dict[str, tuple[float, ...]]:
    return {n: tuple(a + b for a, b in zip(NOMINAL_UR5[n], PERTURBATION[n])) for n in JOINT_ORIGINS}


def ur_description_fk(kinematics, q) -> np.ndarray:
    """tool0 in base_link straight from ur_description's chain: the truth a calibration describes."""
    T = make_transform(rotation_z(np.pi), np.zeros(3))
    for name, angle in zip(JOINT_ORIGINS, q):
        x, y, z, roll, pitch, yaw = kinematics[name]
        T = (
            T
            @ make_transform(rotation_from_rpy(roll, pitch, yaw), (x, y, z))
            @ make_transform(rotation_z(angle), np.zeros(3))
        )
    flange = make_transform(rotation_from_rpy(0.0, -np.pi / 2, -np.pi / 2), np.zeros(3))
    tool0 = make_transform(rotation_from_rpy(np.pi / 2, 0.0, np.pi / 2), np.zeros(3))
    return T @ flange @ tool0


def test_the_nominal_calibration_is_the_model_itself():
    rng = np.random.default_rng(0)
    nominal = UR5Model()
    for q in rng.uniform(-3.0, 3.0, (10, 6)):
        np.testing.assert_allclose(ur_description_fk(NOMINAL_UR5, q), nominal.fk(q), atol=1e-9)
    assert calibrated_urdf(ur5_urdf_path().read_text(), NOMINAL_UR5).count("<joint") >= 6


def test_a_calibration_file_gives_that_arms_kinematics(tmp_path):
    write_ur_calibration(tmp_path / "calibration.yaml", perturbed())
    model = UR5Model.from_kinematics_file(tmp_path / "calibration.yaml")
    nominal = UR5Model()
    rng = np.random.default_rng(1)
    offsets = []
    for q in rng.uniform(-3.0, 3.0, (10, 6)):
        np.testing.assert_allclose(model.fk(q), ur_description_fk(perturbed(), q), atol=1e-9)
        offsets.append(np.linalg.norm(model.fk(q)[:3, 3] - nominal.fk(q)[:3, 3]))
    assert min(offsets) > 5e-4 and np.mean(offsets) > 2e-3  # millimetres: what the nominal model gets wrong
    assert UR5Model.from_kinematics_file("").kinematics_file is None


def test_bad_calibration_files_are_refused_with_the_reason(tmp_path):
    (tmp_path / "empty.yaml").write_text("{}\n")
    with pytest.raises(ValueError, match=r"empty\.yaml: not a UR kinematics calibration"):
        load_ur_calibration(tmp_path / "empty.yaml")
    far = perturbed()
    far["forearm"] = (-0.612, 0.0, 0.0, 0.0, 0.0, 0.0)  # a UR10's forearm
    write_ur_calibration(tmp_path / "ur10.yaml", far)
    with pytest.raises(ValueError, match="forearm is 187 mm"):
        load_ur_calibration(tmp_path / "ur10.yaml")
    with pytest.raises(ValueError, match=r"missing\.yaml"):
        UR5Model.from_kinematics_file(tmp_path / "missing.yaml")
