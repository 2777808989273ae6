"""Demonstration labels: the views aligned with the oracle's tip poses and the pixels they give.

The pick view is the orthographic view whose rays run along the pick tip's z axis, with the grid's
in-plane convention (``R = tilt @ R_BASE_TOPDOWN``, central ray through the workspace centre), so
it is the view the agent would have to find in the grid. A suction cup is round: the agent picks
with in-plane angle 0 in the pick view, so the demonstrated place is re-expressed for that grasp,
``T_place' = T_place @ Rz(-theta_pick)`` (the part then ends where the oracle would have put it).
The place view is aligned with ``T_place'``; the place rotation is ``T_place'``'s angle in it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mira_common.frames import make_transform, rotation_z
from mira_common.views import View, make_view
from mira_policy.agent import pose_to_pixel, rotation_bin


def roll_pitch_of_direction(direction_base: np.ndarray) -> tuple[float, float]:
    """(roll, pitch) of the grid-convention view whose rays run along ``direction_base``.

    ``tilted_view_rotation(r, p)[:, 2] = (-sin p, sin r cos p, -cos r cos p)``.
    """
    d = np.asarray(direction_base, dtype=float)
    d = d / np.linalg.norm(d)
    if d[2] >= 0.0:
        raise ValueError(f"direction {d} does not point down into the table")
    pitch = -math.asin(float(np.clip(d[0], -1.0, 1.0)))
    roll = math.atan2(float(d[1]), float(-d[2]))
    return roll, pitch


def aligned_view(T_base_tip: np.ndarray, projection: str = "orthographic", **view_kwargs) -> View:
    """The view looking along the tip's z axis (grid convention, see the module doc)."""
    roll, pitch = roll_pitch_of_direction(T_base_tip[:3, 2])
    return make_view(projection, roll, pitch, **view_kwargs)


@dataclass(frozen=True)
class PoseLabel:
    u: float  # continuous pixel coordinates of the tip in its aligned view
    v: float
    depth_m: float  # of the tip along the view's rays
    angle_rad: float  # in-plane angle of the tip's x axis in the view

    def pixel(self) -> tuple[int, int]:
        return round(float(self.u)), round(float(self.v))


@dataclass(frozen=True)
class DemonstrationLabels:
    pick_view: View
    place_view: View
    pick: PoseLabel  # of T_base_tip_pick (angle 0: the view is aligned with it)
    place: PoseLabel  # of T_place_for_pick
    theta_pick_rad: float  # the oracle pick's in-plane yaw, dropped (the cup is round)
    T_base_tip_pick: np.ndarray  # the pick the agent would make: oracle pick @ Rz(-theta_pick)
    T_base_tip_place: np.ndarray  # the place for that pick: oracle place @ Rz(-theta_pick)

    def in_view(self) -> bool:
        """Both label pixels fall inside their views."""
        ok = True
        for view, label in ((self.pick_view, self.pick), (self.place_view, self.place)):
            u, v = label.pixel()
            ok = ok and 0 <= u < view.width and 0 <= v < view.height
        return ok

    def place_rotation_bin(self, n_rotations: int) -> int:
        return rotation_bin(self.place.angle_rad, n_rotations)


def demonstration_labels(
    T_base_tip_pick: np.ndarray, T_base_tip_place: np.ndarray, projection: str = "orthographic", **view_kwargs
) -> DemonstrationLabels:
    """Aligned views and label pixels of one oracle pick-and-place (tip poses, z into the surface)."""
    pick_view = aligned_view(T_base_tip_pick, projection, **view_kwargs)
    u, v, depth, theta = pose_to_pixel(pick_view, T_base_tip_pick)
    turn = make_transform(rotation_z(-theta), np.zeros(3))
    T_pick = T_base_tip_pick @ turn
    T_place = T_base_tip_place @ turn
    place_view = aligned_view(T_place, projection, **view_kwargs)
    pu, pv, pdepth, angle = pose_to_pixel(place_view, T_place)
    return DemonstrationLabels(
        pick_view=pick_view,
        place_view=place_view,
        pick=PoseLabel(u, v, depth, 0.0),
        place=PoseLabel(pu, pv, pdepth, angle),
        theta_pick_rad=theta,
        T_base_tip_pick=T_pick,
        T_base_tip_place=T_place,
    )
