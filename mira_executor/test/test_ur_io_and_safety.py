import ast
from pathlib import Path

import numpy as np
import pytest

from mira_common.cell_geometry import DEFAULT_T_FLANGE_TIP
from mira_common.frames import make_transform, rotation_x
from mira_common.primitive_planning import PrimitivePlanner
from mira_common.suction_primitive import plan_suction_primitive
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model
from mira_executor.safety import SafetyConfig, check_speeds, check_waypoints, planning_config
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


def test_safety_margins_reach_the_shared_planner_and_speeds_are_bounded():
    model = UR5Model()
    config = SafetyConfig(link_table_margin_m=0.08)
    planner = PrimitivePlanner(model, DEFAULT_T_FLANGE_TIP, planning_config(config))
    low = HOME_JOINT_POSITIONS + np.array([0.0, 0.8, 0.0, 0.0, 0.0, 0.0])  # shoulder down: the wrist nears the table
    heights = dict(model.link_heights(low))
    assert min(heights.values()) < 0.08
    assert "above the table" in planner.configuration_problem(low)
    assert planner.configuration_problem(HOME_JOINT_POSITIONS) == ""
    assert check_speeds({"transfer": 0.5}, config) == []
    assert "exceeds" in check_speeds({"transfer": 1.5}, config)[0]
