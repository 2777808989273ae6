"""The operator console: a web page served by this node, every button a call on the graph's
public names (``/mira/kit``, ``/mira/stop``, ``/mira_sim/reset_task``, the teach services of
``mira_console.teach_panel``); the console holds no robot logic of its own. What the page shows comes from the graph: node liveness, ``/joint_states``, the
grasp signal, the wrist camera (throttled) and each cycle's action feedback and result.

The state topics are taken only while a page is open, so a console nobody looks at costs the
fits nothing.
"""

from __future__ import annotations

import math
import threading
import time
from contextlib import ExitStack

import cv2
import numpy as np
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from mira_common.action_call import ActionServerGone, ActionServerUnavailable, run_action
from mira_common.cell_stop import STOP_SERVICE
from mira_common.data_dir import cell_data_dir, repository_root
from mira_common.driver_state import ProgramState, SafetyState, SpeedScaling
from mira_common.node_runner import run_node
from mira_common.on_demand_subscription import OnDemandSubscription
from mira_common.ros_conversions import image_from_msg, time_from_msg
from mira_common.ros_views import render_arrays, render_request
from mira_common.served_models import ServedModelsListener, task_name_problem
from mira_common.service_call import ServiceError, call_service, create_client
from mira_common.views import orthographic_view
from mira_console.cycle_history import PICTURES, CycleHistory, new_cycle_id
from mira_console.model_files import ModelFile, ModelFiles
from mira_console.stream_sampler import StreamSampler
from mira_console.teach_panel import TeachPanel, draw_marks
from mira_console.web_server import ConsoleServer, ServerConfig
from mira_interfaces.action import Kit
from mira_interfaces.srv import GetSceneInfo, RenderViews, ResetTask, SetTaskModel

KIT_TIMEOUT_S = 3600.0
MODEL_SCAN_PERIOD_S = 5.0  # checkpoints written by make_model appear in the list within this
RENDER_TIMEOUT_S = 60.0
MAX_TILT_DEG = 45.0  # the view grid's span
TASKS = ("block-insertion", "place-red-in-green")
DISTRIBUTIONS = ("in-distribution", "out-of-distribution")
RESULT_FIELDS = (
    "success",
    "message",
    "scene_id",
    "failure_reason",
    "capture_s",
    "fit_s",
    "render_s",
    "policy_s",
    "motion_s",
    "total_s",
    "fit_iterations",
    "fit_psnr_db",
    "max_joint_states_gap_s",
    "pick_view_index",
    "place_view_index",
    "pick_score",
    "place_score",
)


def encode_png(rgb: np.ndarray) -> bytes:
    ok, png = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise ValueError("PNG encoding failed")
    return png.tobytes()


def depth_picture(depth_m: np.ndarray) -> np.ndarray:
    """Depth as an RGB picture for a person: near bright, far dark (turbo), no surface black."""
    finite = np.isfinite(depth_m)
    out = np.zeros((*depth_m.shape, 3), dtype=np.uint8)
    if finite.any():
        near, far = np.percentile(depth_m[finite], [1, 99])
        scaled = np.clip((far - depth_m) / max(far - near, 1e-6), 0.0, 1.0)
        colored = cv2.applyColorMap((np.nan_to_num(scaled) * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
        out[finite] = colored[finite][..., ::-1]
    return out


class ConsoleNode(Node):
    def __init__(self) -> None:
        super().__init__("console_node")
        p = self.declare_parameter
        config = ServerConfig(
            host=p("host", "127.0.0.1").value,
            port=p("port", 8080).value,
            token=p("token", "").value,
            state_rate_hz=p("state_rate_hz", 5.0).value,
        )
        self.camera_period_s = 1.0 / max(0.1, p("camera_rate_hz", 2.0).value)
        self.watched = list(
            p(
                "watched_nodes",
                ["sim_bridge", "capture_node", "nerf_node", "policy_node", "executor_node", "teach_node"],
            ).value
        )
        data_dir = cell_data_dir(p("data_dir", "").value)
        self.history = CycleHistory(data_dir / "console" / "cycles.jsonl")
        # The checkpoints it offers to serve: the cell's own and the shipped ones.
        self.model_files = ModelFiles([data_dir / "checkpoints", repository_root() / "checkpoints"])
        self.model_list: list[ModelFile] = []
        self.model_scan_at = -math.inf
        self.group = ReentrantCallbackGroup()
        self.lock = threading.Lock()
        self.joints: dict = {}
        self.grasped: dict = {}
        self.camera: bytes | None = None
        self.camera_at = 0.0
        self.camera_seq = 0
        self.camera_times: dict[str, float] = {}
        self.alive: dict[str, bool] = {}
        self.cycle: dict = {"running": False}
        self.kit_handle = None
        # The streams (joint states and the grasp signal at 100 Hz or more, the camera) are sampled
        # ten times a second on a node of their own: a page shows them at state_rate_hz.
        self.sampler = StreamSampler(f"{self.get_name()}_streams", rate_hz=10.0)
        self.streams = self.sampler.node
        stream_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)  # the newest only
        self.topics = [
            OnDemandSubscription(self.streams, JointState, "/joint_states", self.on_joints, stream_qos),
            OnDemandSubscription(self.streams, Bool, "/mira/suction/grasped", self.on_grasped, stream_qos),
            OnDemandSubscription(
                self.streams, Image, p("camera_topic", "/wrist_camera/image_raw").value, self.on_image, stream_qos
            ),
        ]
        # The driver's states (latched but the speed slider, held with the other streams).
        self.program = ProgramState(self, self.group)
        self.safety = SafetyState(self, self.group)
        self.speed_scaling = SpeedScaling(self.streams, on_demand=True)
        self.served_models = ServedModelsListener(self, self.group)
        self.topics.append(self.speed_scaling)
        self.watching = ExitStack()
        self.watching_pages = 0
        self.stop_client = create_client(self, Trigger, STOP_SERVICE, callback_group=self.group)
        self.recover_client = create_client(self, Trigger, "/mira/recover_robot", callback_group=self.group)
        self.model_client = create_client(self, SetTaskModel, "/mira/set_task_model", callback_group=self.group)
        self.reset_client = create_client(self, ResetTask, "/mira_sim/reset_task", callback_group=self.group)
        self.render_client = create_client(self, RenderViews, "/mira/render_views", callback_group=self.group)
        self.render: dict = {}  # the latest view rendered for the scene browser
        self.render_pngs: dict[str, bytes] = {}
        self.render_rgb: np.ndarray | None = None  # and its RGB and view, to draw the taught poses on
        self.render_view = None
        self.scene_info_client = create_client(self, GetSceneInfo, "/mira/scene_info", callback_group=self.group)
        self.scene: dict = {}  # the shown scene's captured images (count, poses) and fit curve
        self.scene_thumbnails: list[bytes] = []
        self.teach = TeachPanel(self, data_dir, self.group, on_scene=self.show_scene, on_poses=self.redraw_marks)
        self.create_timer(1.0, self.poll_graph, callback_group=self.group)
        self.server = ConsoleServer(
            config, self.state, self.resource, self.command, log=lambda m: self.get_logger().error(m)
        ).start()
        where = f"http://{config.host}:{self.server.port}/"
        self.get_logger().info(f"console ready: {where}" + (" (token required)" if config.token else ""))

    # -- what the graph says ---------------------------------------------------------------
    def on_joints(self, msg: JointState) -> None:
        with self.lock:
            self.joints = {
                "names": list(msg.name),
                "positions": [float(v) for v in msg.position],
                "velocities": [float(v) for v in msg.velocity],
                "at": time.monotonic(),
            }

    def on_grasped(self, msg: Bool) -> None:
        with self.lock:
            self.grasped = {"value": bool(msg.data), "at": time.monotonic()}

    def on_image(self, msg: Image) -> None:
        now = time.monotonic()
        if now - self.camera_at < self.camera_period_s:
            return  # throttled: the page needs a glance, not every frame
        try:
            rgb = image_from_msg(msg)
        except ValueError as exc:
            self.get_logger().warning(f"camera frame not shown: {exc}")
            return
        ok, jpeg = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 80])
        if ok:
            with self.lock:
                self.camera, self.camera_at = jpeg.tobytes(), now
                self.camera_seq += 1
                # wall-clock times of the frame (its stamp) and of its arrival: bench/console.py's latency
                self.camera_times = {"stamp_s": time_from_msg(msg.header.stamp), "received_at_s": time.time()}

    def poll_graph(self) -> None:
        if time.monotonic() - self.model_scan_at > MODEL_SCAN_PERIOD_S:
            models = self.model_files.scan()
            with self.lock:
                self.model_list, self.model_scan_at = models, time.monotonic()
            self.teach.scan()
        names = {name for name, _ns in self.get_node_names_and_namespaces()}
        pages = self.server.pages
        with self.lock:
            self.alive = {name: name in names for name in self.watched}
        # Hold the state topics while at least one page is open.
        if pages and not self.watching_pages:
            for topic in self.topics:
                self.watching.enter_context(topic.held())
        elif not pages and self.watching_pages:
            self.watching.close()
            self.watching = ExitStack()
        self.watching_pages = pages

    # -- what the page gets ----------------------------------------------------------------
    def state(self) -> dict:
        now = time.monotonic()
        with self.lock:
            joints = dict(self.joints)
            grasped = dict(self.grasped)
            out = {
                "model_files": [m.summary() for m in self.model_list],
                "nodes": dict(self.alive),
                "camera": {
                    "seq": self.camera_seq,
                    "age_s": now - self.camera_at if self.camera else None,
                    **self.camera_times,
                },
                "cycle": dict(self.cycle),
                "render": dict(self.render),
                "scene": dict(self.scene),
            }
        if joints:
            joints["age_s"] = now - joints.pop("at")
        if grasped:
            grasped["age_s"] = now - grasped.pop("at")
        out["joints"] = joints
        out["grasped"] = grasped
        out["robot"] = {
            "program_running": self.program.running,
            "safety_mode": self.safety.mode,
            "stopped": self.safety.stopped or self.program.stopped,
            "speed_scaling_percent": round(100.0 * self.speed_scaling.fraction, 1),
        }
        served = self.served_models.latest
        out["models"] = None if served is None else {"default_task": served.default_task, "models": served.models}
        out["history"] = self.history.recent(10)
        out["sim"] = self.reset_client.service_is_ready()
        out["teach"] = self.teach.state()
        return out

    def resource(self, path: str) -> tuple[bytes, str] | None:
        """The latest camera frame (``/camera.jpg``) and the stored answer pictures
        (``/cycles/<id>/<name>.png``)."""
        if path == "/camera.jpg":
            with self.lock:
                frame = self.camera
            return (frame, "image/jpeg") if frame is not None else None
        parts = path.strip("/").split("/")
        if len(parts) == 3 and parts[:2] == ["scene", "thumbnail"] and parts[2].removesuffix(".jpg").isdigit():
            index = int(parts[2].removesuffix(".jpg"))
            with self.lock:
                jpeg = self.scene_thumbnails[index] if index < len(self.scene_thumbnails) else None
            return (jpeg, "image/jpeg") if jpeg is not None else None
        if path in ("/render/rgb.png", "/render/depth.png"):
            with self.lock:
                png = self.render_pngs.get(path.removeprefix("/render/").removesuffix(".png"))
            return (png, "image/png") if png is not None else None
        parts = path.strip("/").split("/")
        if len(parts) == 2 and parts[0] == "model-card":  # /model-card/<sha256 prefix>
            with self.lock:
                cards = [m.card for m in self.model_list if m.sha256 == parts[1] and m.card]
            return (cards[0].encode(), "text/plain; charset=utf-8") if cards else None
        if len(parts) == 3 and parts[0] == "cycles" and parts[2].endswith(".png"):
            png = self.history.picture(parts[1], parts[2].removesuffix(".png"))
            return (png, "image/png") if png is not None else None
        return None

    def keep_pictures(self, cycle_id: str, result) -> list[str]:
        """The policy's answer pictures of a Kit result, stored with the cycle; the names kept."""
        kept = []
        for name, msg in zip(
            PICTURES, (result.pick_view_rgb, result.pick_value_map, result.place_view_rgb, result.place_value_map)
        ):
            if not msg.width:
                continue  # oracle poses, or the query refused before answering
            try:
                rgb = image_from_msg(msg)
            except ValueError as exc:
                self.get_logger().warning(f"{name} of cycle {cycle_id} not kept: {exc}")
                continue
            self.history.save_picture(cycle_id, name, encode_png(rgb))
            kept.append(name)
        return kept

    # -- what the page asks ----------------------------------------------------------------
    def command(self, message: dict) -> dict:
        name = message["cmd"]
        handler = {
            "stop": self.cmd_stop,
            "recover": self.cmd_recover,
            "kit": self.cmd_kit,
            "serve_model": self.cmd_serve_model,
            "reset_task": self.cmd_reset_task,
            "mark": self.cmd_mark,
            "render": self.cmd_render,
            "teach_dataset": self.teach.cmd_dataset,
            "teach_scene": self.teach.cmd_scene,
            "teach_click": self.teach.cmd_click_on,
            "teach_arm": self.teach.cmd_arm,
            "teach_try": self.teach.cmd_try,
            "teach_save": self.teach.cmd_save,
            "teach_abandon": self.teach.cmd_abandon,
            "teach_delete": self.teach.cmd_delete,
        }.get(name)
        if handler is None:
            return {
                "success": False,
                "message": f"unknown command {name!r} (stop, recover, kit, serve_model, reset_task, mark, render, "
                "teach_dataset, teach_scene, teach_click, teach_arm, teach_try, teach_save, teach_abandon, teach_delete)",
            }
        return handler(message)

    def cmd_stop(self, _message: dict) -> dict:
        return self.trigger(self.stop_client, "stop", 5.0)

    def cmd_recover(self, _message: dict) -> dict:
        return self.trigger(self.recover_client, "recover", 30.0)

    def trigger(self, client, what: str, timeout_s: float) -> dict:
        """Call a std_srvs/Trigger of the graph; its answer, or why it was not delivered."""
        try:
            answer = call_service(client, Trigger.Request(), timeout_s=timeout_s, wait_for_service_s=2.0)
        except ServiceError as exc:
            return {"success": False, "message": f"{what} not delivered: {exc}"}
        return {"success": answer.success, "message": answer.message}

    def cmd_serve_model(self, message: dict) -> dict:
        task, checkpoint = message.get("task", ""), message.get("checkpoint", "")
        if not isinstance(task, str) or not isinstance(checkpoint, str) or not checkpoint:
            return {"success": False, "message": "serve_model needs a task name and a checkpoint path"}
        try:
            request = SetTaskModel.Request(task=task, checkpoint=checkpoint)
            answer = call_service(self.model_client, request, timeout_s=60.0, wait_for_service_s=2.0)
        except ServiceError as exc:
            return {"success": False, "message": f"model switch not delivered: {exc}"}
        return {"success": answer.success, "message": answer.message}

    def cmd_kit(self, message: dict) -> dict:
        dry_run, task = message.get("dry_run", False), message.get("task", "")
        if not isinstance(dry_run, bool):
            return {"success": False, "message": f"dry_run must be true or false, got {dry_run!r}"}
        if not isinstance(task, str) or (task and task_name_problem(task)):
            return {"success": False, "message": f"task must be a task name or empty, got {str(task)[:80]!r}"}
        with self.lock:
            if self.cycle.get("running"):
                return {"success": False, "message": "a cycle started from this console is still running"}
            self.cycle = {"running": True, "stage": "starting", "progress": 0.0, "detail": "", "dry_run": dry_run}
            self.cycle["started_at_s"] = time.time()
        threading.Thread(target=self.run_kit, args=(dry_run, task), name="console-kit", daemon=True).start()
        return {"success": True, "message": "kit cycle sent"}

    def run_kit(self, dry_run: bool, task: str = "") -> None:
        started = time.monotonic()
        stages: dict[str, float] = {}

        def on_feedback(feedback, _handle) -> None:
            with self.lock:
                if feedback.stage not in stages:
                    stages[feedback.stage] = time.monotonic() - started
                self.cycle.update(stage=feedback.stage, progress=float(feedback.progress), detail=feedback.detail)
                if feedback.fit_iteration:
                    self.cycle.setdefault("psnr_curve", []).append([feedback.fit_iteration, feedback.fit_psnr_db])

        cycle_id = new_cycle_id()
        record: dict = {"id": cycle_id, "dry_run": dry_run, "task": task}
        try:
            goal = Kit.Goal(dry_run=dry_run, task=task)
            outcome = run_action(self, Kit, "/mira/kit", goal, KIT_TIMEOUT_S, on_feedback)
            if not outcome.accepted:
                record.update(success=False, message="the executor refused the goal: another cycle is running")
            else:
                for field in RESULT_FIELDS:
                    value = getattr(outcome.result, field)
                    record[field] = value if not isinstance(value, float) or math.isfinite(value) else None
                record["pictures"] = self.keep_pictures(cycle_id, outcome.result)
        except (ActionServerGone, ActionServerUnavailable, TimeoutError) as exc:
            record.update(success=False, message=str(exc), failure_reason="node_left")
        record["stage_started_s"] = stages
        record["wall_s"] = time.monotonic() - started
        self.history.add_cycle(record)
        with self.lock:
            self.cycle = {"running": False, "last_id": cycle_id, **record}
        if record.get("scene_id"):
            self.show_scene(record["scene_id"])

    def show_scene(self, scene_id: str) -> None:
        """Show the captured images and fit curve of ``scene_id`` (``/mira/scene_info`` of the NeRF node)."""
        try:
            answer = call_service(self.scene_info_client, GetSceneInfo.Request(scene_id=scene_id), 10.0, 2.0)
        except ServiceError as exc:
            self.get_logger().warning(f"scene_info of {scene_id}: {exc}")
            return
        if not answer.success:
            self.get_logger().warning(f"scene_info of {scene_id}: {answer.message}")
            return
        positions = [
            [round(1e3 * c, 1) for c in (p.position.x, p.position.y, p.position.z)] for p in answer.camera_poses
        ]
        with self.lock:
            self.scene_thumbnails = [bytes(t.data) for t in answer.thumbnails]
            self.scene = {
                "seq": self.scene.get("seq", 0) + 1,
                "scene_id": scene_id,
                "thumbnails": len(self.scene_thumbnails),
                "camera_mm": positions,
                "psnr_curve": [[int(i), float(p)] for i, p in zip(answer.curve_iterations, answer.curve_psnr_db)],
            }

    def cmd_reset_task(self, message: dict) -> dict:
        task = message.get("task", "block-insertion")
        distribution = message.get("distribution", "in-distribution")
        seed = message.get("seed", 0)
        if task not in TASKS:
            return {"success": False, "message": f"task must be one of {list(TASKS)}, got {task!r}"}
        if distribution not in DISTRIBUTIONS:
            return {
                "success": False,
                "message": f"distribution must be one of {list(DISTRIBUTIONS)}, got {distribution!r}",
            }
        if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**31:
            return {"success": False, "message": f"seed must be an integer 0..2^31-1, got {seed!r}"}
        if not self.reset_client.service_is_ready():
            return {"success": False, "message": "no simulator on the graph: reset is for the sim cell"}
        try:
            answer = call_service(
                self.reset_client, ResetTask.Request(task=task, seed=seed, distribution=distribution), timeout_s=30.0
            )
        except ServiceError as exc:
            return {"success": False, "message": f"reset_task: {exc}"}
        return {"success": answer.success, "message": answer.message}

    def cmd_render(self, message: dict) -> dict:
        """One orthographic view of the last cycle's scene at the asked roll and pitch (degrees),
        RGB and depth, as the policy sees the scene."""
        angles = {}
        for field in ("roll_deg", "pitch_deg"):
            value = message.get(field)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                return {"success": False, "message": f"{field} must be a number of degrees, got {value!r}"}
            if abs(value) > MAX_TILT_DEG:
                return {"success": False, "message": f"{field} must be within +-{MAX_TILT_DEG:g} deg, got {value}"}
            angles[field] = float(value)
        # The scene being taught, else the last cycle's.
        scene_id = self.teach.state()["scene_id"]
        with self.lock:
            scene_id = scene_id or self.cycle.get("scene_id") or ""
        if not scene_id:
            return {"success": False, "message": "no fitted scene yet: run a kit cycle or prepare a scene to teach"}
        view = orthographic_view(math.radians(angles["roll_deg"]), math.radians(angles["pitch_deg"]))
        try:
            answer = call_service(self.render_client, render_request(scene_id, [view]), RENDER_TIMEOUT_S, 5.0)
        except ServiceError as exc:
            return {"success": False, "message": f"render: {exc}"}
        if not answer.success:
            return {"success": False, "message": f"render: {answer.message}"}
        rgb, depth = render_arrays(answer, 1)
        pngs = {
            "rgb": encode_png(draw_marks(rgb[0], view, self.teach.chosen())),
            "depth": encode_png(depth_picture(depth[0])),
        }
        with self.lock:
            self.render_pngs = pngs
            self.render_rgb, self.render_view = rgb[0], view
            self.render = {
                "seq": self.render.get("seq", 0) + 1,  # the picture's version (marks redrawn: a new one)
                "id": self.render.get("id", 0) + 1,  # the render's: clicks name it
                "scene_id": scene_id,
                **angles,
            }
        return {
            "success": True,
            "message": f"rendered {scene_id} at roll {angles['roll_deg']:g}, pitch {angles['pitch_deg']:g} deg",
        }

    def redraw_marks(self) -> None:
        """The shown render again with the chosen poses drawn on it (a new picture version)."""
        chosen = self.teach.chosen()
        with self.lock:
            if self.render_rgb is not None and self.render_view is not None:
                self.render_pngs["rgb"] = encode_png(draw_marks(self.render_rgb, self.render_view, chosen))
                self.render["seq"] += 1

    def shown_render(self) -> tuple[dict, object]:
        """The render on the page and its view, for a click on it."""
        with self.lock:
            return dict(self.render), self.render_view

    def cmd_mark(self, message: dict) -> dict:
        cycle_id, seated = message.get("id"), message.get("seated")
        if not isinstance(cycle_id, str) or not isinstance(seated, bool):
            return {"success": False, "message": "mark needs the cycle's 'id' and 'seated' true or false"}
        try:
            self.history.mark(cycle_id, seated)
        except ValueError as exc:
            return {"success": False, "message": str(exc)}
        return {"success": True, "message": f"cycle {cycle_id} marked {'seated' if seated else 'not seated'}"}

    def close(self) -> None:
        self.server.stop()
        self.watching.close()
        self.sampler.stop()


def main(args: list[str] | None = None) -> None:
    run_node(ConsoleNode, args)


if __name__ == "__main__":
    main()
