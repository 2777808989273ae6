"""The console's Teach panel: a demonstration taught by clicking on rendered views of a scene.

Every step is a call on the graph: ``/mira/teach_scene`` (capture, fit, pin), ``/mira/pixel_to_pose``
(the policy node turns a click into a tip pose, as it turns its own answers), ``/mira/tool_pose``
(the arm's pose, after a person moved it by hand), ``/mira/execute_pick_place``
("try it"), ``/mira/record_demonstration``, ``/mira/abandon_scene`` and ``/mira/delete_demonstration``.
What the panel keeps is the page's state: the scene being taught, the chosen poses, the
dataset's episodes as read from disk. Long calls run in threads of their own and report in the
state, so Stop and every other button stay live meanwhile.
"""

from __future__ import annotations

import json
import math
import threading
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from rclpy.node import Node

from mira_common.action_call import ActionServerGone, ActionServerUnavailable, run_action
from mira_common.ros_conversions import pose_to_msg, transform_from_msg
from mira_common.served_models import task_name_problem
from mira_common.service_call import ServiceError, call_service, create_client
from mira_common.views import View
from mira_interfaces.action import ExecutePickPlace, TeachScene
from mira_interfaces.srv import AbandonScene, DeleteDemonstration, GetToolPose, PixelToPose, RecordDemonstration

TEACH_SCENE_TIMEOUT_S = 1800.0
RECORD_TIMEOUT_S = 900.0
EPISODE_FILE = "episode.json"
MARK_COLOURS = {"pick": (40, 220, 40), "place": (230, 40, 230)}  # RGB


@dataclass(frozen=True)
class ChosenPose:
    kind: str  # pick | place
    T_base_tip: np.ndarray
    message: str
    source: str = "clicked"  # clicked on a rendered view | freedrive (the arm's pose, moved by hand)
    view_deg: tuple[float, float] | None = None  # roll, pitch of the view clicked in
    pixel: tuple[float, float] | None = None
    angle_deg: float = 0.0

    def summary(self) -> dict:
        x, y, z = (1e3 * self.T_base_tip[:3, 3]).tolist()
        return {
            "xyz_mm": [round(x, 1), round(y, 1), round(z, 1)],
            "tool_z": [round(float(c), 3) for c in self.T_base_tip[:3, 2]],
            "source": self.source,
            "view": None if self.view_deg is None else list(self.view_deg),
            "pixel": None if self.pixel is None else [round(c, 1) for c in self.pixel],
            "angle_deg": self.angle_deg,
            "message": self.message,
        }


def taught_method(poses: list[ChosenPose]) -> str:
    """The episode's ``taught.method`` for how its two poses were shown."""
    sources = {pose.source for pose in poses}
    return sources.pop() if len(sources) == 1 else "clicked and freedrive"


def dataset_episodes(root: Path) -> list[dict]:
    """The complete episodes of a dataset directory, read from their episode.json (newest last)."""
    episodes = []
    for meta_file in sorted(root.glob(f"*/{EPISODE_FILE}")) if root.is_dir() else []:
        if meta_file.parent.name.startswith("."):
            continue
        try:
            meta = json.loads(meta_file.read_text())
        except (OSError, ValueError):
            continue  # being deleted, or not an episode: the next scan tells
        taught = meta.get("taught") or {}
        episodes.append({
            "name": meta_file.parent.name,
            "task": str(meta.get("task", "")),
            "by": str(taught.get("by", "sim oracle" if meta.get("oracle") else "")),
            "at": str(taught.get("at", "")),
            "method": str(taught.get("method", "oracle" if meta.get("oracle") else "")),
        })  # fmt: skip
    return episodes


def draw_marks(rgb: np.ndarray, view: View, poses: list[ChosenPose]) -> np.ndarray:
    """``rgb`` with each chosen tip drawn where it projects into ``view``: a ring at the tip and a
    line along the tool's x axis (its in-plane turn)."""
    out = np.ascontiguousarray(rgb.copy())
    for pose in poses:
        u, v, _ = view.point_to_pixel(pose.T_base_tip[:3, 3])
        if not (math.isfinite(u) and math.isfinite(v)):
            continue
        tip = (round(u), round(v))
        x_u, x_v, _ = view.point_to_pixel(pose.T_base_tip[:3, 3] + 0.02 * pose.T_base_tip[:3, 0])
        colour = MARK_COLOURS[pose.kind]
        cv2.circle(out, tip, 6, colour, 2, cv2.LINE_AA)
        cv2.line(out, tip, (round(x_u), round(x_v)), colour, 2, cv2.LINE_AA)
        cv2.putText(out, pose.kind, (tip[0] + 8, tip[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)
    return out


class TeachPanel:
    def __init__(self, node: Node, data_dir: Path, callback_group, on_scene=None, on_poses=None) -> None:
        self.node = node
        self.on_scene = on_scene  # called with a scene prepared for teaching (the console shows it)
        self.on_poses = on_poses  # called when the chosen poses change (the console redraws them)
        self.demos_dir = data_dir / "demos"
        self.lock = threading.Lock()
        self.scene_id = ""
        self.poses: dict[str, ChosenPose] = {}
        self.status: dict = {"running": False, "activity": "", "message": ""}
        self.dataset = ""
        self.episodes: list[dict] = []
        self.pose_client = create_client(node, PixelToPose, "/mira/pixel_to_pose", callback_group=callback_group)
        self.record_client = create_client(
            node, RecordDemonstration, "/mira/record_demonstration", callback_group=callback_group
        )
        self.abandon_client = create_client(node, AbandonScene, "/mira/abandon_scene", callback_group=callback_group)
        self.delete_client = create_client(
            node, DeleteDemonstration, "/mira/delete_demonstration", callback_group=callback_group
        )
        self.tool_client = create_client(node, GetToolPose, "/mira/tool_pose", callback_group=callback_group)

    # -- state ---------------------------------------------------------------------------------
    def state(self) -> dict:
        with self.lock:
            return {
                "scene_id": self.scene_id,
                "poses": {kind: pose.summary() for kind, pose in self.poses.items()},
                "status": dict(self.status),
                "dataset": self.dataset,
                "episodes": list(self.episodes),
            }

    def scan(self) -> None:
        """Re-read the chosen dataset's episodes (called from the console's poll)."""
        with self.lock:
            dataset = self.dataset
        episodes = dataset_episodes(self.demos_dir / dataset) if dataset else []
        with self.lock:
            if self.dataset == dataset:
                self.episodes = episodes

    def chosen(self) -> list[ChosenPose]:
        with self.lock:
            return list(self.poses.values())

    def poses_changed(self) -> None:
        if self.on_poses is not None:
            self.on_poses()

    def start(self, activity: str, work) -> dict:
        """Run ``work()`` (returns (success, message)) in a thread; refused while another runs."""
        with self.lock:
            if self.status.get("running"):
                return {"success": False, "message": f"teach: {self.status['activity']} is still running"}
            self.status = {"running": True, "activity": activity, "message": "", "progress": 0.0}

        def run() -> None:
            try:
                ok, message = work()
            except (ServiceError, ActionServerGone, ActionServerUnavailable, TimeoutError) as exc:
                ok, message = False, str(exc)
            except Exception as exc:  # the panel must not stay "running" for ever
                self.node.get_logger().error(f"teach {activity} failed: {exc!r}")
                ok, message = False, f"{activity} failed: {exc}"
            with self.lock:
                self.status = {"running": False, "activity": activity, "success": ok, "message": message}

        threading.Thread(target=run, name=f"console-teach-{activity}", daemon=True).start()
        return {"success": True, "message": f"{activity} started"}

    # -- commands ------------------------------------------------------------------------------
    def cmd_dataset(self, message: dict) -> dict:
        dataset = message.get("dataset", "")
        if not isinstance(dataset, str) or (dataset and task_name_problem(dataset)):
            return {
                "success": False,
                "message": f"dataset must be a name (letters, digits, - _ .), got {str(dataset)[:80]!r}",
            }
        with self.lock:
            self.dataset = dataset
        self.scan()
        return {"success": True, "message": f"dataset {dataset}"}

    def cmd_scene(self, message: dict) -> dict:
        with self.lock:
            held = self.scene_id
        if held:
            return {"success": False, "message": f"{held} is being taught: save or abandon it first"}
        iterations = message.get("fit_iterations", 0)
        if isinstance(iterations, bool) or not isinstance(iterations, int) or not 0 <= iterations <= 100_000:
            return {"success": False, "message": f"fit_iterations must be 0..100000, got {iterations!r}"}

        def work() -> tuple[bool, str]:
            def on_feedback(fb, _handle) -> None:
                with self.lock:
                    self.status.update(stage=fb.stage, progress=float(fb.progress), detail=fb.detail)
                    if fb.fit_iteration:
                        self.status.setdefault("psnr_curve", []).append([fb.fit_iteration, fb.fit_psnr_db])

            goal = TeachScene.Goal(fit_max_iterations=iterations)
            outcome = run_action(self.node, TeachScene, "/mira/teach_scene", goal, TEACH_SCENE_TIMEOUT_S, on_feedback)
            if not outcome.accepted:
                return False, "the teach node refused: it is preparing a scene already"
            if outcome.result.success:
                with self.lock:
                    self.scene_id, self.poses = outcome.result.scene_id, {}
                self.poses_changed()
                if self.on_scene is not None:
                    self.on_scene(outcome.result.scene_id)
            return outcome.result.success, outcome.result.message

        return self.start("scene", work)

    def cmd_click_on(self, message: dict) -> dict:
        """A click on the console's shown render: the pick or the place."""
        return self.cmd_click(message, *self.node.shown_render())

    def cmd_click(self, message: dict, render: dict, view: View | None) -> dict:
        """A click on the rendered view ``render`` ({id, scene_id, roll_deg, pitch_deg}) of ``view``."""
        kind = message.get("kind")
        if kind not in ("pick", "place"):
            return {"success": False, "message": f"kind must be 'pick' or 'place', got {kind!r}"}
        values = {}
        for field in ("u", "v", "angle_deg"):
            value = message.get(field, 0.0)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                return {"success": False, "message": f"{field} must be a number, got {value!r}"}
            values[field] = float(value)
        with self.lock:
            scene_id = self.scene_id
        if not scene_id:
            return {"success": False, "message": "no scene to teach on: capture and fit one first"}
        if view is None or render.get("scene_id") != scene_id:
            return {"success": False, "message": "render a view of the scene being taught first, then click on it"}
        if message.get("render_id", render.get("id")) != render.get("id"):
            return {"success": False, "message": "the view changed under the click: click again on the view shown"}
        if not (-0.5 <= values["u"] < view.width - 0.5 and -0.5 <= values["v"] < view.height - 0.5):
            return {"success": False, "message": f"click at ({values['u']:.1f}, {values['v']:.1f}) is outside the view"}
        task = message.get("task", "")
        if not isinstance(task, str) or (task and task_name_problem(task)):
            return {"success": False, "message": f"task must be a task name, got {str(task)[:80]!r}"}
        request = PixelToPose.Request(
            scene_id=scene_id,
            task=task,
            kind=kind,
            view_roll_rad=math.radians(render["roll_deg"]),
            view_pitch_rad=math.radians(render["pitch_deg"]),
            u=values["u"],
            v=values["v"],
            angle_rad=math.radians(values["angle_deg"]),
        )
        try:
            answer = call_service(self.pose_client, request, timeout_s=120.0, wait_for_service_s=2.0)
        except ServiceError as exc:
            return {"success": False, "message": f"pixel_to_pose: {exc}"}
        if not answer.success:
            return {"success": False, "message": f"{kind}: {answer.message}"}
        pose = ChosenPose(
            kind,
            transform_from_msg(answer.tip_pose),
            answer.message,
            view_deg=(render["roll_deg"], render["pitch_deg"]),
            pixel=(values["u"], values["v"]),
            angle_deg=values["angle_deg"],
        )
        with self.lock:
            self.poses[kind] = pose
        self.poses_changed()
        return {"success": True, "message": answer.message}

    def cmd_arm(self, message: dict) -> dict:
        """The arm's tip pose now (moved there by hand, in freedrive) as the pick or the place."""
        kind = message.get("kind")
        if kind not in ("pick", "place"):
            return {"success": False, "message": f"kind must be 'pick' or 'place', got {kind!r}"}
        with self.lock:
            scene_id = self.scene_id
        if not scene_id:
            return {"success": False, "message": "no scene to teach on: capture and fit one first"}
        try:
            answer = call_service(self.tool_client, GetToolPose.Request(), timeout_s=10.0, wait_for_service_s=2.0)
        except ServiceError as exc:
            return {"success": False, "message": f"tool_pose: {exc}"}
        if not answer.success:
            return {"success": False, "message": f"{kind}: {answer.message}"}
        pose = ChosenPose(kind, transform_from_msg(answer.tip_pose), answer.message, source="freedrive")
        with self.lock:
            self.poses[kind] = pose
        self.poses_changed()
        return {"success": True, "message": f"{kind} = the arm's pose: {answer.message}"}

    def both_poses(self) -> tuple[str, ChosenPose, ChosenPose] | str:
        with self.lock:
            scene_id, pick, place = self.scene_id, self.poses.get("pick"), self.poses.get("place")
        if not scene_id:
            return "no scene to teach on: capture and fit one first"
        if pick is None or place is None:
            return "click the pick and the place first"
        return scene_id, pick, place

    def cmd_try(self, _message: dict) -> dict:
        chosen = self.both_poses()
        if isinstance(chosen, str):
            return {"success": False, "message": chosen}
        _scene, pick, place = chosen

        def work() -> tuple[bool, str]:
            goal = ExecutePickPlace.Goal(
                pick_pose=pose_to_msg(pick.T_base_tip), place_pose=pose_to_msg(place.T_base_tip)
            )
            outcome = run_action(self.node, ExecutePickPlace, "/mira/execute_pick_place", goal, 600.0)
            if not outcome.accepted:
                return False, "the executor refused: a cycle is running"
            return outcome.result.success, outcome.result.message

        return self.start("try", work)

    def cmd_save(self, message: dict) -> dict:
        chosen = self.both_poses()
        if isinstance(chosen, str):
            return {"success": False, "message": chosen}
        scene_id, pick, place = chosen
        task, dataset, by = message.get("task", ""), message.get("dataset", ""), message.get("taught_by", "")
        for name, value in (("task", task), ("dataset", dataset)):
            if not isinstance(value, str) or task_name_problem(value):
                return {
                    "success": False,
                    "message": f"{name} must be a name (letters, digits, - _ .), got {str(value)[:80]!r}",
                }
        if not isinstance(by, str) or not by.strip():
            return {"success": False, "message": "say who teaches it (taught by)"}

        def work() -> tuple[bool, str]:
            request = RecordDemonstration.Request(
                scene_id=scene_id,
                dataset=dataset,
                task=task,
                pick_pose=pose_to_msg(pick.T_base_tip),
                place_pose=pose_to_msg(place.T_base_tip),
                taught_by=by,
                method=taught_method([pick, place]),
            )
            answer = call_service(self.record_client, request, timeout_s=RECORD_TIMEOUT_S, wait_for_service_s=2.0)
            if answer.success:
                with self.lock:
                    self.scene_id, self.poses, self.dataset = "", {}, dataset
                self.poses_changed()
            self.scan()
            return answer.success, answer.message

        return self.start("save", work)

    def cmd_abandon(self, _message: dict) -> dict:
        with self.lock:
            scene_id = self.scene_id
        if not scene_id:
            return {"success": False, "message": "no scene is being taught"}
        try:
            answer = call_service(self.abandon_client, AbandonScene.Request(scene_id=scene_id), 30.0, 2.0)
        except ServiceError as exc:
            return {"success": False, "message": f"abandon_scene: {exc}"}
        if answer.success:
            with self.lock:
                self.scene_id, self.poses = "", {}
            self.poses_changed()
        return {"success": answer.success, "message": answer.message}

    def cmd_delete(self, message: dict) -> dict:
        dataset, episode = message.get("dataset", ""), message.get("episode", "")
        if not isinstance(dataset, str) or not isinstance(episode, str):
            return {"success": False, "message": "delete needs the dataset and the episode's name"}
        try:
            request = DeleteDemonstration.Request(dataset=dataset, episode=episode)
            answer = call_service(self.delete_client, request, 30.0, 2.0)
        except ServiceError as exc:
            return {"success": False, "message": f"delete_demonstration: {exc}"}
        self.scan()
        return {"success": answer.success, "message": answer.message}
