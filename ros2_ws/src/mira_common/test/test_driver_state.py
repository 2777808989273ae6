"""The UR driver's states as the graph reads them: safety mode names and what each stop tells the operator."""

from __future__ import annotations

from mira_common.driver_state import MOVING_SAFETY_MODES, SAFETY_MODES, safety_mode_name, stopped_message


def test_safety_modes_by_the_drivers_codes():
    assert safety_mode_name(1) == "normal" and safety_mode_name(3) == "protective_stop"
    assert safety_mode_name(7) == "robot_emergency_stop" and safety_mode_name(99) == "undefined"
    stops = [name for name in SAFETY_MODES.values() if name not in MOVING_SAFETY_MODES]
    assert "protective_stop" in stops and "safeguard_stop" in stops and "normal" not in stops


def test_every_stop_says_what_to_do():
    assert "/mira/recover_robot" in stopped_message("protective_stop")
    assert "button" in stopped_message("robot_emergency_stop")
    assert "safety input" in stopped_message("safeguard_stop")
    assert "fault" in stopped_message("fault") and "teach pendant" in stopped_message("fault")
