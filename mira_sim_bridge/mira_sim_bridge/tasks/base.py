"""Task interface (Ravens-style): build a scene, judge it, and give the oracle's pick/place."""

from __future__ import annotations

import abc
import functools
from dataclasses import dataclass

import numpy as np
import pybullet as p

from mira_common.cell_geometry import DEFAULT_T_FLANGE_TIP
from mira_common.frames import invert_transform, make_transform, rotation_angle, rotation_z
from mira_sim_bridge.objects import body_pose


@dataclass(frozen=True)
class TaskEvaluation:
    success: bool
    position_error_m: float
    rotation_error_rad: float
    position_tolerance_m: float
    rotation_tolerance_rad: float
    message: str


@dataclass(frozen=True)
class OraclePoses:
    """Suction tip poses (tip z into the touched surface) that solve the task."""

    T_base_tip_pick: np.ndarray
    T_base_tip_place: np.ndarray
    object_name: str


@dataclass
class SceneObject:
    name: str
    body_id: int
    movable: bool


@functools.lru_cache(maxsize=1)
def _home_tip_rotation() -> tuple[tuple[float, ...], ...]:
    from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model

    return tuple(map(tuple, UR5Model().fk(HOME_JOINT_POSITIONS, DEFAULT_T_FLANGE_TIP)[:3, :3]))


def home_tip_rotation() -> np.ndarray:
    """The tool's orientation at the home configuration (pointing down): grasps are rolled about
    the tip axis to stay near it, which keeps the IK away from wrist flips."""
    return np.array(_home_tip_rotation())


def top_face_grasp(T_base_object: np.ndarray, grasp_point_object: np.ndarray) -> np.ndarray:
    """Tip pose on a point of the object's top face (object +z up out of it), tip z into it."""
    R = T_base_object[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # tip z = -object z
    return make_transform(R, T_base_object[:3, :3] @ grasp_point_object + T_base_object[:3, 3])


def ranked_rolled_grasps(
    T_base_tip_pick: np.ndarray,
    T_base_object: np.ndarray,
    goal_candidates: list[np.ndarray],
    n_rolls: int = 24,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(T_base_tip_pick, T_base_tip_place) pairs over rolls of the grasp about the tip axis and the
    goal's symmetric candidates, best first: both tip orientations closest to the home tool
    orientation (which keeps the arm away from wrist flips)."""
    R_ref = home_tip_rotation()
    scored = []
    for k in range(n_rolls):
        T_pick = T_base_tip_pick @ make_transform(rotation_z(2 * np.pi * k / n_rolls), np.zeros(3))
        T_tip_object = invert_transform(T_pick) @ T_base_object
        for T_goal in goal_candidates:
            T_place = T_goal @ invert_transform(T_tip_object)
            cost = rotation_angle(R_ref.T @ T_pick[:3, :3]) + rotation_angle(R_ref.T @ T_place[:3, :3])
            scored.append((cost, len(scored), T_pick, T_place))
    scored.sort(key=lambda item: (item[0], item[1]))
    return [(T_pick, T_place) for _, _, T_pick, T_place in scored]


def isabstract_oracle(cls: type) -> bool:
    """Neither oracle method overridden: each default calls the other."""
    return cls.oracle is Task.oracle and cls.oracle_candidates is Task.oracle_candidates


class Task(abc.ABC):
    """One task family. ``build`` creates the bodies; ``evaluate`` and ``oracle`` read the same goal."""

    # Redraw layouts the oracle cannot solve (SimCell.reset_task); off for scenes without a goal.
    needs_solvable_layout: bool = True

    name: str = "task"

    def __init__(self) -> None:
        self.objects: list[SceneObject] = []

    @abc.abstractmethod
    def build(self, client_id: int, rng: np.random.Generator, distribution: str) -> list[str]:
        """Create the scene; returns the names of the objects created."""

    @abc.abstractmethod
    def evaluate(self, client_id: int) -> TaskEvaluation: ...

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        if not isabstract_oracle(cls):
            return
        raise TypeError(f"{cls.__name__} must override oracle() or oracle_candidates()")

    def oracle_candidates(self, client_id: int) -> list[OraclePoses]:
        """Every pick/place the oracle would accept, best first (grasp rolls, goal symmetries).
        Override this or ``oracle``."""
        return [self.oracle(client_id)]

    def oracle(self, client_id: int) -> OraclePoses:
        return self.oracle_candidates(client_id)[0]

    def add_object(self, name: str, body_id: int, movable: bool) -> None:
        self.objects.append(SceneObject(name, body_id, movable))

    def body(self, name: str) -> int:
        for obj in self.objects:
            if obj.name == name:
                return obj.body_id
        raise KeyError(f"no object {name!r} in task {self.name}")

    def object_name(self, body_id: int) -> str | None:
        for obj in self.objects:
            if obj.body_id == body_id:
                return obj.name
        return None

    def is_movable(self, body_id: int) -> bool:
        return any(obj.body_id == body_id and obj.movable for obj in self.objects)

    def object_poses(self, client_id: int) -> dict[str, np.ndarray]:
        return {obj.name: body_pose(client_id, obj.body_id) for obj in self.objects}

    def remove(self, client_id: int) -> None:
        for obj in self.objects:
            p.removeBody(obj.body_id, physicsClientId=client_id)
        self.objects = []
