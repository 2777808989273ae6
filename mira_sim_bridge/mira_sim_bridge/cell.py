"""The simulated kitting cell: a UR5 with a suction cup and a wrist camera over a table (pybullet).

pybullet's world frame is base_link (the robot base at the origin, the table top at z = 0).
DIRECT mode only (GUI without a display kills the process); every call passes this cell's
client id, so several cells can live in one process.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

import numpy as np
import pybullet as p

from mira_common.camera import CameraIntrinsics
from mira_common.cell_geometry import DEFAULT_T_FLANGE_CAMERA, DEFAULT_T_FLANGE_TIP
from mira_common.frames import invert_transform, pos_quat_from_transform, transform_from_pos_quat
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5_JOINT_NAMES
from mira_sim_bridge import rendering
from mira_sim_bridge.pose_distribution import check_distribution
from mira_sim_bridge.rendering import Renderer
from mira_sim_bridge.robot_description import write_cell_robot_urdf
from mira_sim_bridge.table_texture import create_table
from mira_sim_bridge.tasks import OraclePoses, Task, TaskEvaluation, make_task

Result = TypeVar("Result")

# Layouts drawn per reset before giving up on finding one that the caller accepts.
MAX_LAYOUT_ATTEMPTS = 6
# Joints (rad) and body poses (m, quaternion) closer than this to a rendered frame's look the same
# in it (a micrometre at the camera's distance is a thousandth of a pixel).
STILL_SCENE_TOLERANCE = 1e-6

# Table: a thin slab whose top is z = 0, under the workspace and the robot base.
TABLE_X_M = (-0.35, 0.95)
TABLE_Y_M = (-0.7, 0.7)
TABLE_THICKNESS_M = 0.04


@dataclass
class SimCellConfig:
    physics_hz: float = 240.0
    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    T_flange_camera: np.ndarray = field(default_factory=lambda: DEFAULT_T_FLANGE_CAMERA.copy())
    T_flange_tip: np.ndarray = field(default_factory=lambda: DEFAULT_T_FLANGE_TIP.copy())
    camera_near_m: float = 0.02
    camera_far_m: float = 3.0
    initial_joints: np.ndarray = field(default_factory=lambda: HOME_JOINT_POSITIONS.copy())
    joint_max_force_nm: tuple[float, ...] = (330.0, 330.0, 150.0, 56.0, 56.0, 56.0)  # about 2x UR5 ratings
    joint_position_gain: float = 0.25
    joint_velocity_gain: float = 1.0
    settle_time_s: float = 0.75  # after building a scene
    suction_max_force_n: float = 200.0
    # A contact counts as "at the tip" within this distance of the tip plane (along the cup axis).
    tip_contact_band_m: float = 0.004
    use_egl: bool = False  # EGL plugin renderer if it loads (faster at 640x480 on CPU)
    # The simulated arm's own kinematics (a ur_calibration's, mira_common.ur_kinematics); None: nominal.
    kinematics: dict[str, tuple[float, ...]] | None = None
    # Constructor options per task name, for variants of a task's geometry (benchmarks only: a
    # seed then names the variant's scene, which the demonstrations did not see).
    task_options: dict[str, dict] = field(default_factory=dict)


class SimCell:
    def __init__(self, config: SimCellConfig | None = None) -> None:
        self.config = config or SimCellConfig()
        cfg = self.config
        self.client_id = p.connect(p.DIRECT)
        self.renderer = Renderer.TINY
        if cfg.use_egl and rendering.load_egl_renderer(self.client_id):
            self.renderer = Renderer.EGL  # loaded before any body exists, as it must be
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=self.client_id)
        p.setTimeStep(1.0 / cfg.physics_hz, physicsClientId=self.client_id)
        self._steps = 0

        # A textured mat, as on a real table: a uniform top gives multi-view depth nothing to match.
        self.table_id = create_table(
            self.client_id, (TABLE_X_M[0], TABLE_Y_M[0], -TABLE_THICKNESS_M), (TABLE_X_M[1], TABLE_Y_M[1], 0.0)
        )

        # pybullet reads the URDF (and its meshes, by absolute path) at load: the file is not kept
        with tempfile.TemporaryDirectory(prefix="mira_sim_robot_") as urdf_dir:
            self.description = write_cell_robot_urdf(
                cfg.T_flange_tip, cfg.T_flange_camera, Path(urdf_dir), cfg.kinematics
            )
            self.robot_id = p.loadURDF(
                str(self.description.urdf_path),
                useFixedBase=True,
                flags=p.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=self.client_id,
            )
        joints, links = {}, {}
        for j in range(p.getNumJoints(self.robot_id, physicsClientId=self.client_id)):
            info = p.getJointInfo(self.robot_id, j, physicsClientId=self.client_id)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
        self._joint_indices = [joints[name] for name in UR5_JOINT_NAMES]
        self.cup_link = links[self.description.cup_link]
        self.tip_link = links[self.description.tip_link]
        self.camera_link = links[self.description.camera_optical_link]
        # The base sits on the table: never let them collide (nor the shoulder just above it).
        for link in (-1, links["base_link"], links["shoulder_link"]):
            p.setCollisionFilterPair(self.robot_id, self.table_id, link, -1, 0, physicsClientId=self.client_id)
        for j in self._joint_indices:
            p.changeDynamics(self.robot_id, j, linearDamping=0.0, angularDamping=0.0, physicsClientId=self.client_id)

        self._q_target = np.asarray(cfg.initial_joints, dtype=float).copy()
        self._qd_target = np.zeros(6)
        self.suction_on = False
        self._constraint_id: int | None = None
        self._held_body: int | None = None
        self.task: Task | None = None
        self.task_name: str | None = None
        # The last wrist-camera frame and the scene state it shows: a still scene is not rendered again.
        self._camera_frame: tuple[np.ndarray, tuple[np.ndarray, np.ndarray]] | None = None
        self.camera_renders = 0  # frames actually rendered (the others were the still scene's last)
        self.reset_joints(self._q_target)

    # ---- lifetime
    def close(self) -> None:
        if p.isConnected(physicsClientId=self.client_id):
            p.disconnect(physicsClientId=self.client_id)

    def __enter__(self) -> SimCell:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    # ---- time and joints
    @property
    def time_s(self) -> float:
        return self._steps / self.config.physics_hz

    @property
    def step_count(self) -> int:
        return self._steps

    def step(self, n: int = 1) -> None:
        cfg = self.config
        for _ in range(n):
            p.setJointMotorControlArray(
                self.robot_id,
                self._joint_indices,
                p.POSITION_CONTROL,
                targetPositions=list(self._q_target),
                targetVelocities=list(self._qd_target),
                forces=list(cfg.joint_max_force_nm),
                positionGains=[cfg.joint_position_gain] * 6,
                velocityGains=[cfg.joint_velocity_gain] * 6,
                physicsClientId=self.client_id,
            )
            p.stepSimulation(physicsClientId=self.client_id)
            self._steps += 1
            self._update_suction()

    def set_joint_targets(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        q = np.asarray(q, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"joint targets must be 6 finite values, got {q}")
        self._q_target = q.copy()
        self._qd_target = np.zeros(6) if qd is None else np.asarray(qd, dtype=float).copy()

    def joint_targets(self) -> np.ndarray:
        return self._q_target.copy()

    def joint_positions(self) -> np.ndarray:
        states = p.getJointStates(self.robot_id, self._joint_indices, physicsClientId=self.client_id)
        return np.array([s[0] for s in states])

    def joint_velocities(self) -> np.ndarray:
        states = p.getJointStates(self.robot_id, self._joint_indices, physicsClientId=self.client_id)
        return np.array([s[1] for s in states])

    def reset_joints(self, q: np.ndarray) -> None:
        """Teleport the arm (zero velocity) and hold it there."""
        q = np.asarray(q, dtype=float)
        for j, value in zip(self._joint_indices, q):
            p.resetJointState(self.robot_id, j, float(value), 0.0, physicsClientId=self.client_id)
        self.set_joint_targets(q)

    # ---- frames (the simulator's truth, from pybullet's link states)
    def _link_pose(self, link: int) -> np.ndarray:
        state = p.getLinkState(self.robot_id, link, computeForwardKinematics=True, physicsClientId=self.client_id)
        return transform_from_pos_quat(state[4], state[5])

    def true_camera_pose(self) -> np.ndarray:
        return self._link_pose(self.camera_link)

    def true_tip_pose(self) -> np.ndarray:
        return self._link_pose(self.tip_link)

    def robot_contact_force_n(self) -> float:
        """Total normal force (N) between the arm with its tool and everything but a part it holds:
        what a real controller's force limit watches for a protective stop."""
        return float(
            sum(
                contact[9]
                for contact in p.getContactPoints(bodyA=self.robot_id, physicsClientId=self.client_id)
                if contact[2] not in (self.robot_id, self._held_body)
            )
        )

    # ---- suction
    def _cup_contacts(self) -> list[tuple]:
        return [
            c
            for c in p.getContactPoints(bodyA=self.robot_id, linkIndexA=self.cup_link, physicsClientId=self.client_id)
            if c[2] != self.robot_id
        ]

    def cup_in_contact(self) -> bool:
        """Whether the cup touches anything (a part, a fixture, the table)."""
        return len(self._cup_contacts()) > 0

    def _tip_contact_body(self) -> int | None:
        """A movable body touching the cup at its tip face."""
        if self.task is None:
            return None
        T_tip_base = invert_transform(self.true_tip_pose())
        for contact in self._cup_contacts():
            body = contact[2]
            if not self.task.is_movable(body):
                continue  # fixtures, bowls and the table never attach
            z_tip = (T_tip_base[:3, :3] @ np.asarray(contact[5]) + T_tip_base[:3, 3])[2]
            if abs(z_tip) <= self.config.tip_contact_band_m:
                return body
        return None

    def _update_suction(self) -> None:
        if not self.suction_on or self._constraint_id is not None:
            return
        body = self._tip_contact_body()
        if body is None:
            return
        # The constraint's parent frame is relative to the cup link's centre of mass.
        state = p.getLinkState(
            self.robot_id, self.cup_link, computeForwardKinematics=True, physicsClientId=self.client_id
        )
        T_base_com = transform_from_pos_quat(state[0], state[1])
        position, quat = p.getBasePositionAndOrientation(body, physicsClientId=self.client_id)
        T_com_body = invert_transform(T_base_com) @ transform_from_pos_quat(position, quat)
        parent_position, parent_quat = pos_quat_from_transform(T_com_body)
        self._constraint_id = p.createConstraint(
            self.robot_id,
            self.cup_link,
            body,
            -1,
            p.JOINT_FIXED,
            [0.0, 0.0, 0.0],
            parentFramePosition=list(parent_position),
            childFramePosition=[0.0, 0.0, 0.0],
            parentFrameOrientation=list(parent_quat),
            childFrameOrientation=[0.0, 0.0, 0.0, 1.0],
            physicsClientId=self.client_id,
        )
        p.changeConstraint(
            self._constraint_id, maxForce=self.config.suction_max_force_n, physicsClientId=self.client_id
        )
        self._held_body = body

    def set_suction(self, on: bool) -> str:
        if on:
            already = self.suction_on
            self.suction_on = True
            self._update_suction()
            held = self.grasped_object()
            if held is not None:
                return f"suction on: holding {held}"
            return "suction already on, nothing held" if already else "suction on: nothing in contact yet"
        held = self.grasped_object()
        self._release()
        self.suction_on = False
        return f"suction off: released {held}" if held else "suction off"

    def _release(self) -> None:
        if self._constraint_id is not None:
            p.removeConstraint(self._constraint_id, physicsClientId=self.client_id)
        self._constraint_id = None
        self._held_body = None

    def grasped_object(self) -> str | None:
        if self._held_body is None or self.task is None:
            return None
        return self.task.object_name(self._held_body)

    # ---- cameras
    def scene_state(self) -> np.ndarray:
        """The arm's joint positions and every body's pose: all that an image of the cell depends on."""
        parts = [self.joint_positions()]
        for i in range(p.getNumBodies(physicsClientId=self.client_id)):
            body = p.getBodyUniqueId(i, physicsClientId=self.client_id)
            position, orientation = p.getBasePositionAndOrientation(body, physicsClientId=self.client_id)
            parts += [np.asarray(position), np.asarray(orientation)]
        return np.concatenate(parts)

    def render_camera(self) -> tuple[np.ndarray, np.ndarray]:
        """(rgb uint8 HxWx3, depth_m float32 HxW) of the wrist camera at its true pose, through its lens.

        A render costs 0.1-0.2 s of CPU at 640x480: while the scene is still (joints and bodies
        within ``STILL_SCENE_TOLERANCE`` of the last frame's), the last frame is returned instead,
        which is what the renderer would give (it is deterministic)."""
        state = self.scene_state()
        if self._camera_frame is not None:
            last_state, (rgb, depth_m) = self._camera_frame
            if last_state.shape == state.shape and np.abs(last_state - state).max() < STILL_SCENE_TOLERANCE:
                return rgb.copy(), depth_m.copy()
        cfg = self.config
        rgb, depth_m = rendering.render_through_lens(
            self.client_id, self.true_camera_pose(), cfg.intrinsics, cfg.camera_near_m, cfg.camera_far_m, self.renderer
        )
        self._camera_frame = (state, (rgb.copy(), depth_m.copy()))
        self.camera_renders += 1
        return rgb, depth_m

    def render_orthographic(
        self, T_base_view: np.ndarray, width: int, height: int, pixel_size_m: float, near_m: float, far_m: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth orthographic render (mira_common.views.OrthographicView convention)."""
        return rendering.render_orthographic(
            self.client_id, T_base_view, width, height, pixel_size_m, near_m, far_m, self.renderer
        )

    # ---- tasks
    def reset_task(
        self,
        name: str,
        seed: int,
        distribution: str,
        layout_accepted: Callable[[SimCell], bool] | None = None,
    ) -> list[str]:
        """Replace the scene by a fresh one of task ``name`` drawn with ``seed``; returns object names.

        For a task with ``needs_solvable_layout``, ``layout_accepted(self)`` judges each built and
        settled layout (None: the first is kept); a rejected one is redrawn (``layout_attempts``
        counts the layouts built).
        ``mira_sim_bridge.layouts.reset_solvable_task`` accepts those the oracle solves."""
        check_distribution(distribution)
        options = self.config.task_options.get(name, {})
        task = make_task(name, **options)
        self._release()
        self.suction_on = False
        if self.task is not None:
            self.task.remove(self.client_id)
        self.task, self.task_name = None, None
        self._camera_frame = None  # new bodies may take the removed ones' ids
        self.reset_joints(self.config.initial_joints)
        rng = np.random.default_rng(seed)
        # A rejected layout is redrawn from the same generator, so that a seed and the same judge
        # still name one scene; the last attempt is kept whatever the judge says.
        for attempt in range(1, MAX_LAYOUT_ATTEMPTS + 1):
            task = task if attempt == 1 else make_task(name, **options)  # a task keeps per-layout state
            names = task.build(self.client_id, rng, distribution)
            self.task, self.task_name = task, name
            self.step(round(self.config.settle_time_s * self.config.physics_hz))
            if (
                layout_accepted is None
                or not task.needs_solvable_layout
                or attempt == MAX_LAYOUT_ATTEMPTS
                or layout_accepted(self)
            ):
                break
            task.remove(self.client_id)
            self.reset_joints(self.config.initial_joints)
        self.layout_attempts = attempt
        return names

    def _require_task(self) -> Task:
        if self.task is None:
            raise RuntimeError("no task loaded: call reset_task first")
        return self.task

    def evaluate(self) -> TaskEvaluation:
        return self._require_task().evaluate(self.client_id)

    def oracle(self) -> OraclePoses:
        return self._require_task().oracle(self.client_id)

    def oracle_candidates(self) -> list[OraclePoses]:
        return self._require_task().oracle_candidates(self.client_id)

    def trial(self, run: Callable[[], Result]) -> Result:
        """Run ``run()`` (which may step, move and grip), then put the cell back exactly as it was:
        bodies, joints, contacts (pybullet saveState/restoreState), suction and targets, clock."""
        saved = (self._q_target.copy(), self._qd_target.copy(), self.suction_on, self._steps)
        if self._constraint_id is not None:
            raise RuntimeError("cannot run a trial while a part is held")
        state = p.saveState(physicsClientId=self.client_id)
        try:
            return run()
        finally:
            self._release()  # a suction constraint made in the trial is not part of the saved state
            p.restoreState(stateId=state, physicsClientId=self.client_id)
            p.removeState(state, physicsClientId=self.client_id)
            self._q_target, self._qd_target, self.suction_on, self._steps = saved

    def object_poses(self) -> dict[str, np.ndarray]:
        return self._require_task().object_poses(self.client_id) if self.task else {}
