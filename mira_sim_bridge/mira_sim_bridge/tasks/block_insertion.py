"""block-insertion: put an L-shaped block, resting on a tilted stand, into a tilted L-shaped slot."""

from __future__ import annotations

import numpy as np

from mira_common.frames import make_transform, pose_error, rotation_from_rpy
from mira_sim_bridge.objects import (
    COLOURS,
    BoxPart,
    body_pose,
    create_compound,
    create_raised_fixed_part,
    parts_centroid,
    shift_parts,
    stand_parts,
)
from mira_sim_bridge.pose_distribution import sample_tilt
from mira_sim_bridge.tasks.base import OraclePoses, Task, TaskEvaluation, ranked_rolled_grasps, top_face_grasp

ARM_LENGTH_M = 0.06
ARM_WIDTH_M = 0.03  # wide enough for a 12 mm-radius cup on the corner square
BLOCK_HEIGHT_M = 0.03
BLOCK_MASS_KG = 0.1
# Per side. The paper's block-insertion is built on Ravens, whose insertion fixture leaves a 48 mm
# channel for the L's 30 mm arm: 9 mm a side (a 3 mm slot seats only twists within 3 deg and tilts
# within 10 deg: docs/design_notes.md).
SLOT_CLEARANCE_M = 0.009
SLOT_WALL_HEIGHT_M = 0.018
SLOT_WALL_THICKNESS_M = 0.01

# The block's L in corner coordinates: a long arm along x and a short one along y.
_L_CORNER_PARTS = [
    BoxPart.from_bounds((0.0, 0.0, 0.0), (ARM_LENGTH_M, ARM_WIDTH_M, BLOCK_HEIGHT_M)),
    BoxPart.from_bounds((0.0, ARM_WIDTH_M, 0.0), (ARM_WIDTH_M, ARM_LENGTH_M, BLOCK_HEIGHT_M)),
]
_CORNER_TO_COM = -parts_centroid(_L_CORNER_PARTS)
BLOCK_PARTS = shift_parts(_L_CORNER_PARTS, _CORNER_TO_COM)  # body frame at the centre of mass
# The corner square's centre on the top face: the cup sits fully on the block there.
GRASP_POINT_BLOCK = np.array([ARM_WIDTH_M / 2, ARM_WIDTH_M / 2, BLOCK_HEIGHT_M]) + _CORNER_TO_COM
# Block footprint's bounding-box centre, in the block frame.
_BBOX_CENTER_BLOCK = np.array([ARM_LENGTH_M / 2, ARM_LENGTH_M / 2, BLOCK_HEIGHT_M / 2]) + _CORNER_TO_COM


def slot_fixture_parts(clearance_m: float = SLOT_CLEARANCE_M) -> list[BoxPart]:
    """Fixture frame: origin at the slot floor's centre, z up out of the slot. The cavity is the
    block's L grown by the clearance (per side); the L's missing square is filled."""
    h, c, t = ARM_LENGTH_M / 2, clearance_m, SLOT_WALL_THICKNESS_M
    hw, floor = SLOT_WALL_HEIGHT_M, 0.008
    outer = h + c + t
    return [
        BoxPart.from_bounds((-outer, -outer, -floor), (outer, outer, 0.0)),
        BoxPart.from_bounds((-outer, -outer, 0.0), (-h - c, outer, hw)),
        BoxPart.from_bounds((h + c, -outer, 0.0), (outer, outer, hw)),
        BoxPart.from_bounds((-h - c, -outer, 0.0), (h + c, -h - c, hw)),
        BoxPart.from_bounds((-h - c, h + c, 0.0), (h + c, outer, hw)),
        # the L's notch: corner coordinates [w, 2w] x [w, 2w] about the bounding-box centre
        BoxPart.from_bounds((ARM_WIDTH_M - h + c, ARM_WIDTH_M - h + c, 0.0), (h + c, h + c, hw)),
    ]


# Block pose in the fixture frame when seated: footprint centred on the slot, resting on its floor.
T_FIXTURE_BLOCK_GOAL = make_transform(
    np.eye(3), np.array([-_BBOX_CENTER_BLOCK[0], -_BBOX_CENTER_BLOCK[1], BLOCK_HEIGHT_M / 2])
)

STAND_MARGIN_M = 0.012
POSITION_TOLERANCE_M = 0.01
ROTATION_TOLERANCE_RAD = np.radians(15.0)
# A block resting on the slot's floor anywhere the walls let it is seated too: in a tilted 9 mm slot
# it slides into the downhill corner, up to 12.7 mm from the goal's centre.
IN_CAVITY_MARGIN_M = 0.001
ON_FLOOR_TOLERANCE_M = 0.003
# Stand and fixture centres: inside the arm's comfortable reach, apart by at least this.
REACH_X_M = (0.38, 0.62)
REACH_Y_M = (-0.22, 0.22)
MIN_SEPARATION_M = 0.19
# Raised tilted parts must not stand between the base and each other: the forearm reaches low
# over anything on the line from the base to a steep pick or place.
MIN_BEARING_SEPARATION_RAD = np.radians(20.0)


# A steep pick or place puts the wrist and forearm above the part, out along its surface normal:
# other raised parts must stay clear of that corridor (the arm collided with them otherwise), and
# the approach point (the primitive backs off 10 cm along the normal) must stay within easy reach.
CORRIDOR_LENGTH_M = 0.25
CORRIDOR_CLEARANCE_M = 0.05
RAISED_PART_RADIUS_M = 0.065  # footprint radius of a stand, fixture or bowl (with margin)
APPROACH_DISTANCE_M = 0.10
MAX_APPROACH_RADIUS_M = 0.64  # horizontal distance of the approach point from the base axis


def bearings_apart(a_xy: np.ndarray, b_xy: np.ndarray, min_rad: float = MIN_BEARING_SEPARATION_RAD) -> bool:
    difference = np.arctan2(a_xy[1], a_xy[0]) - np.arctan2(b_xy[1], b_xy[0])
    return abs(np.arctan2(np.sin(difference), np.cos(difference))) >= min_rad


def corridor_clear(a_xy: np.ndarray, a_normal: np.ndarray, b_xy: np.ndarray, b_radius_m: float) -> bool:
    """Whether a part of radius ``b_radius_m`` at ``b_xy`` is clear of the arm's corridor over the
    part at ``a_xy`` whose surface normal (unit, base frame) is ``a_normal``."""
    end = a_xy + CORRIDOR_LENGTH_M * np.asarray(a_normal)[:2]
    segment = end - a_xy
    s = float(np.clip(np.dot(b_xy - a_xy, segment) / max(np.dot(segment, segment), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(b_xy - (a_xy + s * segment))) >= b_radius_m + CORRIDOR_CLEARANCE_M


def approach_in_reach(xy: np.ndarray, normal: np.ndarray) -> bool:
    return float(np.linalg.norm(xy + APPROACH_DISTANCE_M * np.asarray(normal)[:2])) <= MAX_APPROACH_RADIUS_M


def raised_parts_compatible(points: list[np.ndarray], normals: list[np.ndarray], min_separation_m: float) -> bool:
    """Raised tilted parts apart in distance and bearing, out of each other's arm corridors, and
    each approachable."""
    if not all(approach_in_reach(xy, n) for xy, n in zip(points, normals)):
        return False
    for i, (a, na) in enumerate(zip(points, normals)):
        for j, (b, nb) in enumerate(zip(points, normals)):
            if j <= i:
                continue
            if np.linalg.norm(a - b) < min_separation_m or not bearings_apart(a, b):
                return False
            if not (corridor_clear(a, na, b, RAISED_PART_RADIUS_M) and corridor_clear(b, nb, a, RAISED_PART_RADIUS_M)):
                return False
    return True


def sample_separated_xy(
    rng: np.random.Generator, normals: list[np.ndarray], min_separation_m: float
) -> list[np.ndarray]:
    """Positions in the reach region for raised parts with these surface normals (see
    raised_parts_compatible)."""
    for _ in range(5000):
        points = [np.array([rng.uniform(*REACH_X_M), rng.uniform(*REACH_Y_M)]) for _ in normals]
        if raised_parts_compatible(points, normals, min_separation_m):
            return points
    raise RuntimeError("could not place the parts apart")


def place_on_stand(
    client_id: int, tilt: tuple[float, float, float], xy_m: np.ndarray, footprint_half_m: float
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """A stand tilted by (roll, pitch, yaw) at ``xy_m``; returns (T_base_stand, downhill lip signs, bodies)."""
    R = rotation_from_rpy(*tilt)
    parts, signs = stand_parts((footprint_half_m, footprint_half_m), R)
    _, T_stand, created = create_raised_fixed_part(client_id, parts, R, xy_m, COLOURS["wood"])
    return T_stand, signs, created


class BlockInsertion(Task):
    name = "block-insertion"

    def __init__(self, slot_clearance_m: float = SLOT_CLEARANCE_M) -> None:
        super().__init__()
        if not 0.0 < slot_clearance_m < ARM_WIDTH_M:
            raise ValueError(f"slot_clearance_m must be in (0, {ARM_WIDTH_M}), got {slot_clearance_m}")
        self.slot_clearance_m = slot_clearance_m
        self.T_base_goal: np.ndarray | None = None

    def build(self, client_id: int, rng: np.random.Generator, distribution: str) -> list[str]:
        stand_tilt, fixture_tilt = sample_tilt(rng, distribution), sample_tilt(rng, distribution)
        R_fixture = rotation_from_rpy(*fixture_tilt)
        normals = [rotation_from_rpy(*stand_tilt)[:, 2], R_fixture[:, 2]]
        stand_xy, fixture_xy = sample_separated_xy(rng, normals, MIN_SEPARATION_M)
        half = ARM_LENGTH_M / 2
        T_stand, signs, stand_bodies = place_on_stand(client_id, stand_tilt, stand_xy, half + STAND_MARGIN_M)
        for i, body in enumerate(stand_bodies):
            self.add_object("stand" if i == 0 else "stand_post", body, movable=False)
        # Block in the downhill corner, 1 mm off the lips and the plate, aligned with the stand.
        bbox_in_stand = np.array([*(signs * (STAND_MARGIN_M - 0.001)), BLOCK_HEIGHT_M / 2 + 0.001])
        T_stand_block = make_transform(np.eye(3), bbox_in_stand - [*_BBOX_CENTER_BLOCK[:2], 0.0])
        block = create_compound(client_id, BLOCK_PARTS, T_stand @ T_stand_block, COLOURS["red"], BLOCK_MASS_KG)
        self.add_object("block", block, movable=True)

        _, T_fixture, fixture_bodies = create_raised_fixed_part(
            client_id, slot_fixture_parts(self.slot_clearance_m), R_fixture, fixture_xy, COLOURS["fixture"]
        )
        for i, body in enumerate(fixture_bodies):
            self.add_object("fixture" if i == 0 else "fixture_post", body, movable=False)
        self.T_base_goal = T_fixture @ T_FIXTURE_BLOCK_GOAL
        return [obj.name for obj in self.objects]

    def evaluate(self, client_id: int) -> TaskEvaluation:
        T_block = body_pose(client_id, self.body("block"))
        position_error, rotation_error = pose_error(T_block, self.T_base_goal)  # the L has no symmetry
        at_goal = position_error <= POSITION_TOLERANCE_M or self.rests_in_cavity(T_block)
        success = at_goal and rotation_error <= ROTATION_TOLERANCE_RAD
        verdict = "block seated in the slot" if success else "block not in the slot"
        return TaskEvaluation(
            success,
            position_error,
            rotation_error,
            POSITION_TOLERANCE_M,
            ROTATION_TOLERANCE_RAD,
            f"{verdict}: {position_error * 1e3:.1f} mm, {np.degrees(rotation_error):.1f} deg from the goal",
        )

    def rests_in_cavity(self, T_base_block: np.ndarray) -> bool:
        """Within the clearance of the goal across the slot, on its floor (goal frame = fixture axes)."""
        offset = self.T_base_goal[:3, :3].T @ (T_base_block[:3, 3] - self.T_base_goal[:3, 3])
        across_ok = np.all(np.abs(offset[:2]) <= self.slot_clearance_m + IN_CAVITY_MARGIN_M)
        return bool(across_ok and abs(offset[2]) <= ON_FLOOR_TOLERANCE_M)

    def oracle_candidates(self, client_id: int) -> list[OraclePoses]:
        T_block = body_pose(client_id, self.body("block"))
        pairs = ranked_rolled_grasps(top_face_grasp(T_block, GRASP_POINT_BLOCK), T_block, [self.T_base_goal])
        return [OraclePoses(T_pick, T_place, "block") for T_pick, T_place in pairs]


__all__ = ["BlockInsertion"]
