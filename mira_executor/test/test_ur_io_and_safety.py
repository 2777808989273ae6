import ast
from pathlib import Path

import numpy as np
import pytest

from mira_common.frames import make_transform, rotation_x
from mira_common.suction_primitive import plan_suction_primitive
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model
from mira_executor.safety import SafetyConfig, check_joint_paths, check_waypoints
from mira_executor.ur_io import SuctionIOConfig, grasped_from_digital_inputs, valve_request

DOWN = rotation_x(np.pi)


def test_valve_and_sensor_mapping():
    config = SuctionIOConfig(valve_pin=3, sensor_pin=5)
    assert valve_request(True, config) == (1, 3, 1.0)
    assert valve_request(False, config) == (1, 3, 0.0)
    assert grasped_from_digital_inputs([(4, True), (5, True)], config) is True
    assert grasped_from_digital_inputs([(5, False)], config) is False
    assert grasped_from_digital_inputs([(4, True)], config) is None
    assert grasped_from_digital_inputs([(5, True)], SuctionIOConfig(sensor_pin=5, sensor_active_high=False)) is False
    with pytest.raises(ValueError, match="0-17"):
        SuctionIOConfig(valve_pin=40)


def test_ur_msgs_is_imported_only_by_the_hardware_adapter():
    package = Path(__file__).resolve().parents[1] / "mira_executor"
    for module in package.glob("*.py"):
        names = {a.name for n in ast.walk(ast.parse(module.read_text())) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module or "" for n in ast.walk(ast.parse(module.read_text())) if isinstance(n, ast.ImportFrom)}
        uses_ur_msgs = any(name.split(".")[0] == "ur_msgs" for name in names)
        assert uses_ur_msgs == (module.name == "ur_io_adapter.py"), module.name


def test_safety_refuses_waypoints_outside_the_box_or_below_the_table():
    config = SafetyConfig()
    inside = plan_suction_primitive(make_transform(DOWN, (0.5, 0.0, 0.05)), make_transform(DOWN, (0.5, 0.2, 0.05)))
    assert check_waypoints(inside, config) == []
    outside = plan_suction_primitive(make_transform(DOWN, (1.0, 0.0, 0.05)), make_transform(DOWN, (0.5, 0.2, 0.05)))
    assert any("outside the workspace box" in p for p in check_waypoints(outside, config))
    below = plan_suction_primitive(make_transform(DOWN, (0.5, 0.0, -0.02)), make_transform(DOWN, (0.5, 0.2, 0.05)))
    assert any("below the table margin" in p for p in check_waypoints(below, config))


def test_safety_refuses_joint_paths_near_limits_or_the_table():
    model, config = UR5Model(), SafetyConfig()
    ok = check_joint_paths([[HOME_JOINT_POSITIONS]], ["home"], model, config, [0.5])
    assert ok == []
    near_limit = HOME_JOINT_POSITIONS.copy()
    near_limit[2] = model.upper_limits[2] - 0.001
    assert "limit" in check_joint_paths([[near_limit]], ["x"], model, config, [0.5])[0]
    low = HOME_JOINT_POSITIONS + np.array([0.0, 0.9, 0.0, 0.0, 0.0, 0.0])  # shoulder down: the wrist meets the table
    assert "above the table" in check_joint_paths([[low]], ["x"], model, config, [0.5])[0]
    assert "speed" in check_joint_paths([[HOME_JOINT_POSITIONS]], ["x"], model, config, [1.5])[0]
