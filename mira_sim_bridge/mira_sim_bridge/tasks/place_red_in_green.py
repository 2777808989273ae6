"""place-red-in-green: pick the red block off its tilted stand and put it in a green bowl."""

from __future__ import annotations

import numpy as np

from mira_common.frames import make_transform, rotation_angle, rotation_from_rpy, rotation_z
from mira_sim_bridge.objects import COLOURS, BoxPart, body_pose, create_compound, create_raised_fixed_part
from mira_sim_bridge.pose_distribution import sample_tilt
from mira_sim_bridge.tasks.base import OraclePoses, Task, TaskEvaluation, ranked_rolled_grasps, top_face_grasp
from mira_sim_bridge.tasks.block_insertion import (
    REACH_X_M,
    REACH_Y_M,
    approach_in_reach,
    bearings_apart,
    corridor_clear,
    place_on_stand,
)

CUBE_SIZE_M = 0.04
CUBE_MASS_KG = 0.08
STAND_MARGIN_M = 0.012
BOWL_INNER_HALF_M = 0.05
BOWL_WALL_HEIGHT_M = 0.025
BOWL_WALL_THICKNESS_M = 0.008
DISTRACTOR_BOWL_INNER_HALF_M = 0.035
DISTRACTOR_COLOURS = ("blue", "yellow", "purple", "orange", "cyan", "brown", "white", "pink")
# Where distractors may lie (wider than the reach region of the task's own parts).
SCENE_X_M = (0.27, 0.73)
SCENE_Y_M = (-0.42, 0.42)


def cube_parts(size_m: float) -> list[BoxPart]:
    return [BoxPart((size_m / 2,) * 3, (0.0, 0.0, 0.0))]


def bowl_parts(inner_half_m: float, wall_height_m: float = BOWL_WALL_HEIGHT_M) -> list[BoxPart]:
    """A square open container; frame at the inner floor's centre, z up out of it."""
    a, t, h, floor = inner_half_m, BOWL_WALL_THICKNESS_M, wall_height_m, 0.006
    o = a + t
    return [
        BoxPart.from_bounds((-o, -o, -floor), (o, o, 0.0)),
        BoxPart.from_bounds((-o, -o, 0.0), (-a, o, h)),
        BoxPart.from_bounds((a, -o, 0.0), (o, o, h)),
        BoxPart.from_bounds((-a, -o, 0.0), (a, -a, h)),
        BoxPart.from_bounds((-a, a, 0.0), (a, o, h)),
    ]


def _footprint_radius(kind: str) -> float:
    return {
        "stand": np.hypot(CUBE_SIZE_M / 2 + STAND_MARGIN_M + 0.006, CUBE_SIZE_M / 2 + STAND_MARGIN_M + 0.006),
        "bowl": np.hypot(BOWL_INNER_HALF_M + BOWL_WALL_THICKNESS_M, BOWL_INNER_HALF_M + BOWL_WALL_THICKNESS_M),
        "small_bowl": np.hypot(DISTRACTOR_BOWL_INNER_HALF_M + 0.008, DISTRACTOR_BOWL_INNER_HALF_M + 0.008),
        "block": np.hypot(0.02, 0.02),
    }[kind]


class PlaceRedInGreen(Task):
    name = "place-red-in-green"
    position_tolerance_m = BOWL_INNER_HALF_M - CUBE_SIZE_M / 2  # the cube's centre may be this far off

    def __init__(self) -> None:
        super().__init__()
        self.bowl_names: list[str] = []

    def _sample_layout(self, rng: np.random.Generator, kinds: list[str], normals: list[np.ndarray]) -> list[np.ndarray]:
        """Positions for ``kinds``; the first ``len(normals)`` are raised tilted parts with these
        surface normals, kept apart in bearing and out of each other's arm corridors."""
        n_primary = len(normals)
        for _ in range(2000):
            xy, radii = [], []
            for i, kind in enumerate(kinds):
                ranges = (REACH_X_M, REACH_Y_M) if i < n_primary else (SCENE_X_M, SCENE_Y_M)
                for _ in range(200):
                    candidate = np.array([rng.uniform(*ranges[0]), rng.uniform(*ranges[1])])
                    r = _footprint_radius(kind)
                    apart = all(np.linalg.norm(candidate - q) >= r + rq + 0.01 for q, rq in zip(xy, radii))
                    if i < n_primary:
                        n = normals[i]
                        apart = (
                            apart
                            and approach_in_reach(candidate, n)
                            and all(
                                bearings_apart(candidate, q)
                                and corridor_clear(candidate, n, q, rq)
                                and corridor_clear(q, nq, candidate, r)
                                for q, rq, nq in zip(xy[:i], radii[:i], normals[:i])
                            )
                        )
                    if apart:
                        xy.append(candidate)
                        radii.append(r)
                        break
                else:
                    break
            if len(xy) == len(kinds):
                return xy
        raise RuntimeError("could not lay the scene out without overlaps")

    def build(self, client_id: int, rng: np.random.Generator, distribution: str) -> list[str]:
        n_bowls = int(rng.integers(1, 3))
        n_distractors = int(rng.integers(5, 11))
        distractor_kinds = [str(k) for k in rng.choice(["block", "small_bowl"], size=n_distractors, p=[0.6, 0.4])]
        kinds = ["stand"] + ["bowl"] * n_bowls + distractor_kinds
        stand_tilt = sample_tilt(rng, distribution)
        R_bowls = [rotation_from_rpy(*sample_tilt(rng, distribution)) for _ in range(n_bowls)]
        normals = [rotation_from_rpy(*stand_tilt)[:, 2]] + [R[:, 2] for R in R_bowls]
        layout = self._sample_layout(rng, kinds, normals)

        T_stand, signs, stand_bodies = place_on_stand(
            client_id, stand_tilt, layout[0], CUBE_SIZE_M / 2 + STAND_MARGIN_M
        )
        for i, body in enumerate(stand_bodies):
            self.add_object("stand" if i == 0 else "stand_post", body, movable=False)
        T_stand_cube = make_transform(np.eye(3), [*(signs * (STAND_MARGIN_M - 0.001)), CUBE_SIZE_M / 2 + 0.001])
        cube = create_compound(client_id, cube_parts(CUBE_SIZE_M), T_stand @ T_stand_cube, COLOURS["red"], CUBE_MASS_KG)
        self.add_object("red_block", cube, movable=True)

        for b, R in enumerate(R_bowls):
            body, _, created = create_raised_fixed_part(
                client_id, bowl_parts(BOWL_INNER_HALF_M), R, layout[1 + b], COLOURS["green"]
            )
            name = f"green_bowl_{b}"
            self.bowl_names.append(name)
            for i, created_body in enumerate(created):
                self.add_object(name if i == 0 else f"{name}_post", created_body, movable=False)

        colours = rng.permutation(len(DISTRACTOR_COLOURS))
        for d, (kind, xy) in enumerate(zip(distractor_kinds, layout[1 + n_bowls :])):
            colour = COLOURS[DISTRACTOR_COLOURS[colours[d % len(colours)]]]
            R = rotation_z(rng.uniform(-np.pi, np.pi))
            if kind == "block":
                size = float(rng.uniform(0.03, 0.04))
                T = make_transform(R, (xy[0], xy[1], size / 2 + 0.001))
                body = create_compound(client_id, cube_parts(size), T, colour, 0.06)
                self.add_object(f"distractor_block_{d}", body, movable=True)
            else:
                parts = bowl_parts(DISTRACTOR_BOWL_INNER_HALF_M, 0.02)
                body = create_compound(client_id, parts, make_transform(R, (xy[0], xy[1], 0.006)), colour)
                self.add_object(f"distractor_bowl_{d}", body, movable=False)
        return [obj.name for obj in self.objects]

    def _bowl_goals(self, client_id: int) -> list[tuple[str, np.ndarray]]:
        goals = []
        for name in self.bowl_names:
            T_bowl = body_pose(client_id, self.body(name))
            for k in range(4):  # the cube looks the same under quarter turns
                T_goal = T_bowl @ make_transform(rotation_z(k * np.pi / 2), (0.0, 0.0, CUBE_SIZE_M / 2 + 0.002))
                goals.append((name, T_goal))
        return goals

    def evaluate(self, client_id: int) -> TaskEvaluation:
        T_cube = body_pose(client_id, self.body("red_block"))
        best = None
        for name in self.bowl_names:
            T_bowl = body_pose(client_id, self.body(name))
            local = T_bowl[:3, :3].T @ (T_cube[:3, 3] - T_bowl[:3, 3])
            inside = np.all(np.abs(local[:2]) <= BOWL_INNER_HALF_M) and -0.002 <= local[2] <= BOWL_WALL_HEIGHT_M + 0.01
            error = float(np.linalg.norm(local - [0.0, 0.0, CUBE_SIZE_M / 2]))
            # Tilt of the cube against the bowl, up to the cube's quarter-turn symmetry about z.
            tilt = min(
                rotation_angle(T_bowl[:3, :3].T @ T_cube[:3, :3] @ rotation_z(k * np.pi / 2).T) for k in range(4)
            )
            if best is None or (inside, -error) > (best[0], -best[1]):
                best = (bool(inside), error, float(tilt), name)
        inside, error, tilt, name = best
        message = f"red block {'inside' if inside else 'not in'} {name}: {error * 1e3:.1f} mm from its centre"
        return TaskEvaluation(inside, error, tilt, self.position_tolerance_m, np.pi, message)

    def oracle_candidates(self, client_id: int) -> list[OraclePoses]:
        T_cube = body_pose(client_id, self.body("red_block"))
        T_pick0 = top_face_grasp(T_cube, np.array([0.0, 0.0, CUBE_SIZE_M / 2]))
        pairs = ranked_rolled_grasps(T_pick0, T_cube, [T for _, T in self._bowl_goals(client_id)])
        return [OraclePoses(T_pick, T_place, "red_block") for T_pick, T_place in pairs]
