"""Safety checks on a planned primitive, before anything moves.

A plan is refused whole, with every reason, when a waypoint leaves the configured workspace
box, the tip or any arm link comes closer to the table than its margin, a joint path leaves
the joint limits, or the requested speeds exceed the joint velocity limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mira_common.suction_primitive import Waypoint
from mira_common.ur5 import UR5_JOINT_NAMES, UR5Model


@dataclass(frozen=True)
class SafetyConfig:
    # Box (base_link, metres) every tip waypoint must lie in: the table's reachable workspace.
    box_min_m: tuple[float, float, float] = (0.15, -0.55, 0.0)
    box_max_m: tuple[float, float, float] = (0.85, 0.55, 0.6)
    table_z_m: float = 0.0
    tip_table_margin_m: float = 0.003  # the cup may touch parts lying on the table, not the table
    link_table_margin_m: float = 0.03  # every arm link origin stays this far above the table
    joint_limit_margin_rad: float = 0.01
    max_speed_fraction: float = 1.0  # of each joint's velocity limit

    @classmethod
    def from_lists(cls, box_min: list[float], box_max: list[float], **kwargs: float) -> SafetyConfig:
        if len(box_min) != 3 or len(box_max) != 3 or np.any(np.asarray(box_min) >= np.asarray(box_max)):
            raise ValueError(f"workspace box needs min < max in x, y, z; got {box_min} .. {box_max}")
        return cls(box_min_m=tuple(box_min), box_max_m=tuple(box_max), **kwargs)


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


def check_joint_paths(
    paths: list[list[np.ndarray]], names: list[str], model: UR5Model, config: SafetyConfig, speed_fractions: list[float]
) -> list[str]:
    """Reasons the joint paths are unsafe: joint limits, link clearance over the table, speeds."""
    problems = []
    for name, path, speed in zip(names, paths, speed_fractions):
        if speed > config.max_speed_fraction:
            problems.append(
                f"{name}: speed {speed:.2f} of the joint velocity limits exceeds {config.max_speed_fraction:.2f}"
            )
        for q in path:
            if not model.within_limits(q, config.joint_limit_margin_rad):
                bad = [
                    UR5_JOINT_NAMES[i]
                    for i in range(6)
                    if not (
                        model.lower_limits[i] + config.joint_limit_margin_rad
                        <= q[i]
                        <= model.upper_limits[i] - config.joint_limit_margin_rad
                    )
                ]
                problems.append(f"{name}: {', '.join(bad)} within {config.joint_limit_margin_rad} rad of a limit")
                break
            low = [(link, z) for link, z in model.link_heights(q) if z < config.table_z_m + config.link_table_margin_m]
            if low:
                link, z = low[0]
                problems.append(
                    f"{name}: {link} would pass {z - config.table_z_m:.3f} m above the table (margin {config.link_table_margin_m:.3f} m)"
                )
                break
    return problems
