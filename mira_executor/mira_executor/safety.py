"""Safety checks on a primitive, before anything moves.

Here: every tip waypoint inside the configured workspace box and above the table by its
margin, and speeds within the joint velocity limits. The joint paths themselves (joint
limits, every arm link above the table by ``link_table_margin_m``, no branch flips) are
checked by the shared primitive planner, configured from the same SafetyConfig
(``planning_config``), so there is one implementation of each check.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mira_common.primitive_planning import PrimitivePlanningConfig
from mira_common.suction_primitive import Waypoint


@dataclass(frozen=True)
class SafetyConfig:
    # Box (base_link, metres) every tip waypoint must lie in: the table's reachable workspace.
    box_min_m: tuple[float, float, float] = (0.15, -0.55, 0.0)
    box_max_m: tuple[float, float, float] = (0.85, 0.55, 0.6)
    table_z_m: float = 0.0
    tip_table_margin_m: float = 0.003  # the cup may touch parts lying on the table, not the table
    link_table_margin_m: float = 0.03  # every arm link origin stays this far above the table
    max_speed_fraction: float = 1.0  # of each joint's velocity limit

    @classmethod
    def from_lists(cls, box_min: list[float], box_max: list[float], **kwargs: float) -> SafetyConfig:
        if len(box_min) != 3 or len(box_max) != 3 or np.any(np.asarray(box_min) >= np.asarray(box_max)):
            raise ValueError(f"workspace box needs min < max in x, y, z; got {box_min} .. {box_max}")
        return cls(box_min_m=tuple(box_min), box_max_m=tuple(box_max), **kwargs)


def planning_config(config: SafetyConfig) -> PrimitivePlanningConfig:
    """The shared planner's settings that enforce this safety config on the joint paths."""
    return PrimitivePlanningConfig(min_link_height_m=config.table_z_m + config.link_table_margin_m)


def check_speeds(speed_fractions: dict[str, float], config: SafetyConfig) -> list[str]:
    return [
        f"{name} speed {value:.2f} of the joint velocity limits exceeds {config.max_speed_fraction:.2f}"
        for name, value in speed_fractions.items()
        if not 0.0 < value <= config.max_speed_fraction
    ]


def check_waypoints(waypoints: list[Waypoint], config: SafetyConfig) -> list[str]:
    """Reasons the tip waypoints are unsafe ([] if none)."""
    problems = []
    lo, hi = np.asarray(config.box_min_m), np.asarray(config.box_max_m)
    for wp in waypoints:
        p = wp.T_base_tip[:3, 3]
        if not np.all(np.isfinite(wp.T_base_tip)):
            problems.append(f"{wp.name}: pose is not finite")
            continue
        if np.any(p < lo) or np.any(p > hi):
            problems.append(
                f"{wp.name}: tip {np.round(p, 3).tolist()} m is outside the workspace box {lo.tolist()} .. {hi.tolist()}"
            )
        if p[2] < config.table_z_m + config.tip_table_margin_m:
            problems.append(
                f"{wp.name}: tip {p[2]:.3f} m is below the table margin ({config.table_z_m + config.tip_table_margin_m:.3f} m)"
            )
    return problems
