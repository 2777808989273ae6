"""How the suction valve and the vacuum sensor map onto the UR controller's IO (no ROS imports).

The valve is a digital output (``ur_msgs/srv/SetIO`` with ``fun = 1``, set digital out) and
the vacuum switch a digital input read from ``/io_and_status_controller/io_states``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

FUN_SET_DIGITAL_OUT = 1  # ur_msgs/srv/SetIO's function code for a standard digital output


@dataclass(frozen=True)
class SuctionIOConfig:
    valve_pin: int = 0  # digital output that opens the vacuum valve
    sensor_pin: int = 0  # digital input of the vacuum switch (sealed cup)
    sensor_active_high: bool = True

    def __post_init__(self) -> None:
        if not (0 <= self.valve_pin <= 17 and 0 <= self.sensor_pin <= 17):
            raise ValueError(f"UR digital pins are 0-17 (standard 0-7, configurable 8-15, tool 16-17), got {self}")


def valve_request(on: bool, config: SuctionIOConfig) -> tuple[int, int, float]:
    """(fun, pin, state) of the SetIO request that switches the valve."""
    return FUN_SET_DIGITAL_OUT, config.valve_pin, 1.0 if on else 0.0


def grasped_from_digital_inputs(states: Iterable[tuple[int, bool]], config: SuctionIOConfig) -> bool | None:
    """Whether the cup holds a part, from (pin, state) pairs; None when the sensor pin is absent."""
    for pin, state in states:
        if pin == config.sensor_pin:
            return bool(state) if config.sensor_active_high else not bool(state)
    return None
