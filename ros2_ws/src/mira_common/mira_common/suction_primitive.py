"""The suction pick-and-place primitive as a list of tip waypoints (pure NumPy).

Poses are of the suction cup TIP frame in base_link; its z axis points into the surface it
touches (the approach direction). Each waypoint is a motion followed by an optional suction
change: ``suction`` (True on, False off, None unchanged) is applied once the motion ends, and
``until_contact`` motions stop as soon as the cup touches something. ``linear`` asks for a
straight-line tip path (descents, lifts, retreats); otherwise any joint-space path will do.

The cup is round, so the pick fixes the part's motion only up to a turn of the cup about its own
axis: turning the pick and the place tip poses by the same angle about their z axes takes the
part to the same place pose (``T_place Rz(a) (T_pick Rz(a))^-1 = T_place T_pick^-1``; every
waypoint is turned alike, so the straight moves are the same lines), with the wrist elsewhere
and the joint-space transfer on another path. ``cup_turned_primitives`` lists those
alternatives for the planner to take the first it can execute when the unturned one is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mira_common.frames import make_transform, rotation_z, translation


@dataclass(frozen=True)
class SuctionPrimitiveConfig:
    approach_distance_m: float = 0.10  # pre-pick / pre-place: back along the tip z axis
    lift_height_m: float = 0.15  # after the grasp, straight up in base z
    contact_overtravel_m: float = 0.02  # how far past the pick pose the descent may go
    place_offset_m: float = 0.004  # release this far before the place pose (the part drops in)
    retreat_distance_m: float = 0.10  # after release, back along the tip z axis

    def __post_init__(self) -> None:
        for name in ("approach_distance_m", "lift_height_m", "contact_overtravel_m", "retreat_distance_m"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class Waypoint:
    name: str
    T_base_tip: np.ndarray  # 4x4 tip pose to reach
    suction: bool | None  # set after the motion (None: leave as is)
    until_contact: bool  # stop the motion as soon as the cup touches
    linear: bool = False  # straight-line tip path


# Cup turns tried after the unturned primitive, nearest first (radians).
CUP_TURNS_RAD: tuple[float, ...] = tuple(np.radians(a) for a in (30, -30, 60, -60, 90, -90, 120, -120, 150, -150, 180))


def _along_tip_z(T_base_tip: np.ndarray, distance_m: float) -> np.ndarray:
    return T_base_tip @ translation((0.0, 0.0, distance_m))


def _raised(T_base_tip: np.ndarray, height_m: float) -> np.ndarray:
    T = T_base_tip.copy()
    T[2, 3] += height_m
    return T


def plan_suction_primitive(
    T_base_tip_pick: np.ndarray, T_base_tip_place: np.ndarray, config: SuctionPrimitiveConfig | None = None
) -> list[Waypoint]:
    """pre_pick, pick (descend until contact, suction on), lift, transfer, pre_place,
    place (descend, suction off), retreat."""
    config = config or SuctionPrimitiveConfig()
    T_pick = np.asarray(T_base_tip_pick, dtype=float)
    T_place = np.asarray(T_base_tip_place, dtype=float)
    for name, T in (("pick", T_pick), ("place", T_place)):
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"T_base_tip_{name} must be a finite 4x4 transform")
    T_pre_pick = _along_tip_z(T_pick, -config.approach_distance_m)
    T_pre_place = _along_tip_z(T_place, -config.approach_distance_m)
    T_lift = _raised(T_pick, config.lift_height_m)
    # Transfer at whichever is higher: the lift or the pre-place pose raised by the lift height's margin.
    T_transfer = _raised(T_pre_place, max(0.0, T_lift[2, 3] - T_pre_place[2, 3]))
    return [
        Waypoint("pre_pick", T_pre_pick, None, False),
        Waypoint("pick", _along_tip_z(T_pick, config.contact_overtravel_m), True, True, linear=True),
        Waypoint("lift", T_lift, None, False, linear=True),
        Waypoint("transfer", T_transfer, None, False),
        Waypoint("pre_place", T_pre_place, None, False, linear=True),
        Waypoint("place", _along_tip_z(T_place, -config.place_offset_m), False, False, linear=True),
        Waypoint("retreat", _along_tip_z(T_place, -config.retreat_distance_m), None, False, linear=True),
    ]


def turned_about_tip_z(T_base_tip: np.ndarray, angle_rad: float) -> np.ndarray:
    """The tip pose turned by ``angle_rad`` about its own z axis (the cup's axis)."""
    return np.asarray(T_base_tip, dtype=float) @ make_transform(rotation_z(angle_rad), np.zeros(3))


def cup_turned_primitives(
    T_base_tip_pick: np.ndarray,
    T_base_tip_place: np.ndarray,
    config: SuctionPrimitiveConfig | None = None,
    turns_rad: tuple[float, ...] = CUP_TURNS_RAD,
) -> list[list[Waypoint]]:
    """The primitive unturned, then with pick and place both turned about the cup axis by each of
    ``turns_rad``: alternatives that move the part the same way (module docstring)."""
    return [plan_suction_primitive(T_base_tip_pick, T_base_tip_place, config)] + [
        plan_suction_primitive(turned_about_tip_z(T_base_tip_pick, a), turned_about_tip_z(T_base_tip_place, a), config)
        for a in turns_rad
    ]


def cup_turn_rad(alternative: int, turns_rad: tuple[float, ...] = CUP_TURNS_RAD) -> float:
    """The cup turn of ``cup_turned_primitives``' alternative number ``alternative`` (0: unturned)."""
    if not 0 <= alternative <= len(turns_rad):
        raise ValueError(f"alternative must be in 0..{len(turns_rad)}, got {alternative}")
    return 0.0 if alternative == 0 else turns_rad[alternative - 1]


def cup_turn_deg(alternative: int, turns_rad: tuple[float, ...] = CUP_TURNS_RAD) -> int | None:
    """``cup_turn_rad`` in whole degrees, for records and messages; None when nothing ran (-1)."""
    return None if alternative < 0 else round(float(np.degrees(cup_turn_rad(alternative, turns_rad))))
