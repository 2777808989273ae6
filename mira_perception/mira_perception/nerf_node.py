"""NeRF node: ``/mira/fit_scene`` fits a radiance field per capture, ``/mira/render_views`` renders it.

``/mira/save_scene`` writes a fitted scene to a file and ``/mira/load_scene`` reads one back (its
renders are the fit's, bit for bit): benchmarks run new policies on the fits earlier ones saw.
``/mira/pin_scene`` keeps a scene being taught from being dropped for newer ones, and
``/mira/scene_info`` says what a scene was made from (thumbnails of its captured images and their
poses) and how its fit went (the training PSNR curve), for the operator console.
The method lives in ``mira_perception.nerf`` (no ROS); this node converts messages, keeps
the most recent scenes (a bounded number), and answers bad requests with
``success=false`` and the reason while it keeps serving. A fit goal with a ``stream_id`` fits
that capture's views as they land on ``/mira/capture/views`` (the capture node publishes them),
from half the capture on (``nerf.trainer.fit_stream``); a fit goal can be cancelled.
"""

from __future__ import annotations

import itertools
import json
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import cv2
import numpy as np
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import CompressedImage

from mira_common.camera import CameraIntrinsics
from mira_common.capture_set import CaptureSet
from mira_common.captured_views import CAPTURED_VIEWS_QOS, CAPTURED_VIEWS_TOPIC, captured_view_from_msg
from mira_common.data_dir import cell_data_dir, confined_path
from mira_common.fit_budget import DEFAULT_FIT_ITERATIONS, ITERATION_FIT_TIME_LIMIT_S, fit_budget_problems
from mira_common.freed_memory import release_freed_memory
from mira_common.node_runner import FINISHED_GOAL_KEPT_S, run_node
from mira_common.request_errors import unexpected_failure
from mira_common.ros_conversions import (
    capture_set_from_msg,
    depth_to_msg,
    pose_to_msg,
    rgb_to_msg,
    transforms_from_msgs,
)
from mira_common.torch_device import torch_device
from mira_common.views import OrthographicView
from mira_interfaces.action import FitScene
from mira_interfaces.msg import CapturedView
from mira_interfaces.srv import GetSceneInfo, LoadScene, PinScene, RenderViews, SaveScene
from mira_perception.nerf.scene import Scene
from mira_perception.nerf.scene_file import SavedScene, load_scene, save_scene
from mira_perception.nerf.trainer import FitConfig, fit_stream
from mira_perception.nerf.view_stream import CaptureAbandoned, ViewStream

# Streams of captures no fit has claimed yet (views may land before their fit goal) are kept,
# the newest few only: a capture streamed with no fit behind it holds no memory for long.
MAX_UNCLAIMED_STREAMS = 2


def scenes_to_drop(oldest_first: list[str], pinned: set[str], max_scenes: int) -> list[str]:
    """The scenes to drop so that ``max_scenes`` unpinned ones are kept, the newest; pinned ones stay."""
    unpinned = [scene for scene in oldest_first if scene not in pinned]
    return unpinned[: max(0, len(unpinned) - max_scenes)]


THUMBNAIL_WIDTH_PX = 96


@dataclass
class SceneRecord:
    """What the operator sees of a fitted scene besides its renders."""

    thumbnails_jpeg: list[bytes] = field(default_factory=list)
    T_base_camera: list[np.ndarray] = field(default_factory=list)
    curve: list[tuple[int, float]] = field(default_factory=list)  # (iteration, training PSNR dB)


def capture_thumbnails(capture: CaptureSet, width_px: int = THUMBNAIL_WIDTH_PX) -> list[bytes]:
    """Each captured image as a small JPEG (a few kB each)."""
    out = []
    for rgb in capture.images:
        height_px = max(1, round(rgb.shape[0] * width_px / rgb.shape[1]))
        small = cv2.resize(np.ascontiguousarray(rgb[..., ::-1]), (width_px, height_px), interpolation=cv2.INTER_AREA)
        ok, jpeg = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 80])
        out.append(jpeg.tobytes() if ok else b"")  # one per image: the poses stay aligned
    return out


class NerfNode(Node):
    def __init__(self) -> None:
        super().__init__("nerf_node")
        p = self.declare_parameter
        self.time_budget_s = p("time_budget_s", ITERATION_FIT_TIME_LIMIT_S).value
        self.max_iterations = p("max_iterations", DEFAULT_FIT_ITERATIONS).value
        self.max_scenes = p("max_scenes", 3).value
        # Pinned scenes are kept beside the newest max_scenes; their number is bounded too.
        self.max_pinned_scenes = p("max_pinned_scenes", 2).value
        self.max_render_pixels = p("max_render_pixels", 20_000_000).value
        self.depth_estimator = p("depth_estimator", "median").value
        self.render_haze_opacity = p("render_haze_opacity", FitConfig().render_haze_opacity).value
        self.render_workers = p("render_workers", FitConfig().render_workers).value
        # Scene files and capture sets named in requests stay inside it (mira_common.data_dir).
        self.data_dir = cell_data_dir(p("data_dir", "").value)
        # A device that is not there stops the node at start with the reason.
        self.device = str(torch_device(p("device", "auto").value))
        # Each scene with the fit's statistics (written with it by /mira/save_scene).
        self.scenes: OrderedDict[str, SavedScene] = OrderedDict()
        self.pinned: set[str] = set()
        self.records: dict[str, SceneRecord] = {}  # thumbnails and fit curve, of fitted scenes only
        self.scenes_lock = threading.Lock()
        self.fit_lock = threading.Lock()
        self.ids = itertools.count(1)
        self.streams: OrderedDict[str, ViewStream] = OrderedDict()  # by stream_id, oldest first
        self.streams_lock = threading.Lock()
        self.fitting: ViewStream | None = None  # the stream of the fit in progress (failing it cancels the fit)
        self.create_subscription(
            CapturedView,
            CAPTURED_VIEWS_TOPIC,
            self.on_captured_view,
            CAPTURED_VIEWS_QOS,
            callback_group=MutuallyExclusiveCallbackGroup(),
        )
        ActionServer(
            self,
            FitScene,
            "/mira/fit_scene",
            execute_callback=self.execute_fit,
            goal_callback=self.on_fit_goal,
            cancel_callback=self.on_fit_cancel,
            callback_group=ReentrantCallbackGroup(),
            result_timeout=FINISHED_GOAL_KEPT_S,  # a goal holds its capture set
        )
        self.create_service(
            RenderViews, "/mira/render_views", self.on_render, callback_group=MutuallyExclusiveCallbackGroup()
        )
        files = MutuallyExclusiveCallbackGroup()  # saves and loads one at a time, beside fits and renders
        self.create_service(SaveScene, "/mira/save_scene", self.on_save, callback_group=files)
        self.create_service(LoadScene, "/mira/load_scene", self.on_load, callback_group=files)
        self.create_service(PinScene, "/mira/pin_scene", self.on_pin, callback_group=files)
        self.create_service(GetSceneInfo, "/mira/scene_info", self.on_scene_info, callback_group=files)
        self.get_logger().info(
            f"nerf node ready: fit budget {self.max_iterations} iterations (at most {self.time_budget_s:.0f} s), "
            f"keeps {self.max_scenes} scenes, scene files under {self.data_dir}, "
            f"device {self.device}"
        )

    # -- fitting ---------------------------------------------------------------------------
    def on_fit_goal(self, goal: FitScene.Goal) -> GoalResponse:
        if self.fit_lock.locked():
            self.get_logger().warning("fit refused: another fit is running")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def on_fit_cancel(self, goal_handle) -> CancelResponse:
        stream = self.fitting
        if stream is None:
            return CancelResponse.REJECT
        stream.fail("the fit was cancelled")  # the fit ends at its next iteration
        return CancelResponse.ACCEPT

    def stream_for(self, stream_id: str) -> ViewStream:
        """The stream of ``stream_id``, made on its first view or its fit goal, whichever comes first."""
        with self.streams_lock:
            stream = self.streams.get(stream_id)
            if stream is None:
                stream = self.streams[stream_id] = ViewStream()
                unclaimed = [key for key, kept in self.streams.items() if kept is not self.fitting]
                for key in unclaimed[: max(0, len(unclaimed) - MAX_UNCLAIMED_STREAMS)]:
                    self.streams.pop(key).fail("dropped: newer captures streamed meanwhile")
            return stream

    def on_captured_view(self, msg: CapturedView) -> None:
        if not msg.stream_id:
            return
        stream = self.stream_for(msg.stream_id)
        stream.expected_views = int(msg.views_total)
        if msg.ended:
            if msg.failure:
                stream.fail(f"capture failed: {msg.failure}")
            elif len(stream) != msg.views_total:
                stream.fail(f"the capture ended with {msg.views_total} views but {len(stream)} arrived")
            else:
                stream.finish()
            return
        if msg.index != len(stream):
            stream.fail(f"view {len(stream)} of the capture never arrived (view {msg.index} did)")
            return
        try:
            view = captured_view_from_msg(msg)
            stream.add(view.image, view.T_base_camera, view.intrinsics, view.joint_positions, view.stamp_s)
        except ValueError as exc:  # add() has failed the stream already; a bad message has not
            stream.fail(f"view {msg.index}: {exc}")

    def load_capture(self, goal: FitScene.Goal) -> CaptureSet:
        if len(goal.capture_set.images) == 0:
            if not goal.capture_dir:
                raise ValueError("capture set is empty and no capture_dir was given")
            return CaptureSet.load(confined_path(goal.capture_dir, self.data_dir, "capture_dir"))
        capture = capture_set_from_msg(goal.capture_set)
        capture.validate()
        return capture

    def execute_fit(self, goal_handle) -> FitScene.Result:
        result = FitScene.Result()
        with self.fit_lock:
            goal = goal_handle.request
            try:
                problems = fit_budget_problems(goal.time_budget_s, goal.max_iterations)
                if problems:
                    raise ValueError("; ".join(problems))
                if goal.stream_id:
                    stream = self.stream_for(goal.stream_id)
                else:
                    capture = self.load_capture(goal)
                    stream = ViewStream.of(capture)
            except (ValueError, OSError, KeyError) as exc:
                result.success, result.message = False, f"bad capture set: {exc}"
                self.get_logger().error(result.message)
                goal_handle.abort()
                return result
            config = FitConfig(
                device=self.device,
                time_budget_s=goal.time_budget_s or self.time_budget_s,
                max_iterations=goal.max_iterations or self.max_iterations,
                render_haze_opacity=float(self.render_haze_opacity),
                render_workers=int(self.render_workers),
            )

            curve: list[tuple[int, float]] = []

            def progress(iteration: int, loss: float, psnr_db: float, elapsed_s: float) -> None:
                curve.append((iteration, round(psnr_db, 3)))
                done = min(1.0, max(elapsed_s / config.time_budget_s, iteration / config.max_iterations))
                goal_handle.publish_feedback(
                    FitScene.Feedback(
                        iteration=iteration, loss=loss, psnr_db=psnr_db, elapsed_s=elapsed_s, progress=done
                    )
                )

            self.fitting = stream
            try:
                scene, stats = fit_stream(stream, config, progress)
                capture = stream.capture_set()
            except CaptureAbandoned as exc:
                result.success, result.message = False, f"fit abandoned: {exc}"
                self.get_logger().warning(result.message)
                if goal_handle.is_cancel_requested:
                    goal_handle.canceled()
                else:
                    goal_handle.abort()
                return result
            except ValueError as exc:
                result.success, result.message = False, f"fit refused: {exc}"
                self.get_logger().error(result.message)
                goal_handle.abort()
                return result
            except Exception as exc:  # abort the goal instead of leaving the client waiting
                result.success, result.message = False, unexpected_failure(self.get_logger(), "fit", exc)
                goal_handle.abort()
                return result
            finally:
                self.fitting = None
                with self.streams_lock:
                    if goal.stream_id:
                        self.streams.pop(goal.stream_id, None)
            info = {
                "iterations": stats.iterations,
                "fit_s": round(stats.elapsed_s, 2),
                "final_psnr_db": round(stats.final_psnr_db, 3),
                "occupancy_fraction": round(stats.occupancy_fraction, 4),
                "views": len(capture),
            }
            record = SceneRecord(capture_thumbnails(capture), list(capture.T_base_camera), curve)
            scene_id = self.keep(SavedScene(scene, info), record)
            result.success = True
            result.scene_id = scene_id
            result.iterations = stats.iterations
            result.fit_s = stats.elapsed_s
            result.final_psnr_db = stats.final_psnr_db
            result.occupancy_fraction = stats.occupancy_fraction
            result.while_capturing_s = stats.while_capturing_s
            result.message = (
                f"{scene_id}: {len(capture)} views, {stats.iterations} iterations in {stats.elapsed_s:.1f} s, "
                f"training PSNR {stats.final_psnr_db:.1f} dB on {stats.device}"
            )
            self.get_logger().info(f"fit {result.message}")
            goal_handle.succeed()
            del capture, scene
            release_freed_memory()  # else each fit leaves the process at its peak size
            return result

    def keep(self, saved: SavedScene, record: SceneRecord | None = None) -> str:
        """Store a scene under a new id, dropping the oldest unpinned ones beyond ``max_scenes``."""
        scene_id = f"scene-{next(self.ids):04d}"
        with self.scenes_lock:
            self.scenes[scene_id] = saved
            self.records[scene_id] = record or SceneRecord()
            self.drop_beyond_limit()
        return scene_id

    def drop_beyond_limit(self) -> None:
        """Drop the oldest unpinned scenes beyond ``max_scenes`` (lock held)."""
        for dropped in scenes_to_drop(list(self.scenes), self.pinned, self.max_scenes):
            del self.scenes[dropped]
            self.records.pop(dropped, None)
            self.get_logger().info(f"dropped {dropped} (keeping {self.max_scenes} scenes besides pinned ones)")

    def on_pin(self, request: PinScene.Request, response: PinScene.Response) -> PinScene.Response:
        with self.scenes_lock:
            if not request.scene_id and not request.pinned:
                released = sorted(self.pinned)
                self.pinned.clear()
                self.drop_beyond_limit()
                response.success, response.message = True, f"unpinned every scene ({released or 'none was'})"
            elif request.scene_id not in self.scenes:
                response.success = False
                response.message = f"unknown scene id {request.scene_id!r}; known: {list(self.scenes)}"
            elif request.pinned and request.scene_id not in self.pinned and len(self.pinned) >= self.max_pinned_scenes:
                response.success = False
                response.message = (
                    f"{len(self.pinned)} scenes are pinned already ({sorted(self.pinned)}, max_pinned_scenes "
                    f"{self.max_pinned_scenes}): record or abandon one first"
                )
            else:
                if request.pinned:
                    self.pinned.add(request.scene_id)
                else:
                    self.pinned.discard(request.scene_id)
                    self.drop_beyond_limit()
                response.success = True
                response.message = f"{request.scene_id} {'pinned' if request.pinned else 'unpinned'}"
        if response.success:  # one call site per severity: rclpy refuses a site whose severity changes
            self.get_logger().info(f"pin: {response.message}")
        else:
            self.get_logger().warning(f"pin: {response.message}")
        return response

    def kept(self, scene_id: str) -> SavedScene:
        """The scene stored under ``scene_id``; ValueError naming the known ones if there is none."""
        with self.scenes_lock:
            saved = self.scenes.get(scene_id)
            known = list(self.scenes)
        if saved is None:
            raise ValueError(f"unknown scene id {scene_id!r}; known: {known}")
        return saved

    def on_scene_info(self, request: GetSceneInfo.Request, response: GetSceneInfo.Response) -> GetSceneInfo.Response:
        with self.scenes_lock:
            saved, record = self.scenes.get(request.scene_id), self.records.get(request.scene_id)
            known = list(self.scenes)
        if saved is None or record is None:
            response.success, response.message = False, f"unknown scene id {request.scene_id!r}; known: {known}"
            return response
        for jpeg in record.thumbnails_jpeg:
            response.thumbnails.append(CompressedImage(format="jpeg", data=jpeg))
        response.camera_poses = [pose_to_msg(T) for T in record.T_base_camera]
        response.curve_iterations = [int(i) for i, _ in record.curve]
        response.curve_psnr_db = [float(p) for _, p in record.curve]
        response.info_json = json.dumps(saved.info)
        response.success = True
        response.message = (
            f"{request.scene_id}: {len(record.thumbnails_jpeg)} captured images, {len(record.curve)} fit reports"
        )
        return response

    # -- scene files -------------------------------------------------------------------------
    def on_save(self, request: SaveScene.Request, response: SaveScene.Response) -> SaveScene.Response:
        try:
            kept = self.kept(request.scene_id)
            path = confined_path(request.path, self.data_dir, "path")
            try:
                extra = json.loads(request.info_json) if request.info_json else {}
            except json.JSONDecodeError as exc:
                raise ValueError(f"info_json is not JSON: {exc}") from None
            if not isinstance(extra, dict):
                raise ValueError(f"info_json must be a JSON object, got {type(extra).__name__}")
        except ValueError as exc:  # json.JSONDecodeError is a ValueError
            response.success, response.message = False, f"save refused: {exc}"
            self.get_logger().warning(response.message)
            return response
        try:
            path = save_scene(kept.scene, path, {**kept.info, **extra})
        except OSError as exc:
            response.success, response.message = False, f"save failed: {exc}"
            self.get_logger().error(response.message)
            return response
        except Exception as exc:  # answer instead of leaving the caller waiting
            response.success, response.message = False, unexpected_failure(self.get_logger(), "save", exc)
            return response
        response.success, response.size_bytes = True, path.stat().st_size
        response.message = f"{request.scene_id} written to {path} ({response.size_bytes / 1e6:.1f} MB)"
        self.get_logger().info(f"save {response.message}")
        return response

    def on_load(self, request: LoadScene.Request, response: LoadScene.Response) -> LoadScene.Response:
        try:
            saved = load_scene(confined_path(request.path, self.data_dir, "path"), self.device)
        except ValueError as exc:
            response.success, response.message = False, f"load refused: {exc}"
            self.get_logger().warning(response.message)
            return response
        except Exception as exc:
            response.success, response.message = False, unexpected_failure(self.get_logger(), "load", exc)
            return response
        saved.scene.render_workers = int(self.render_workers)  # this machine's; the images do not depend on it
        response.scene_id = self.keep(saved)
        response.info_json = json.dumps(saved.info)
        response.success = True
        response.message = f"{response.scene_id}: read from {request.path}"
        self.get_logger().info(f"load {response.message}")
        return response

    # -- rendering -------------------------------------------------------------------------
    def parse_render(self, request: RenderViews.Request) -> tuple[Scene, str, list, CameraIntrinsics | None]:
        """The scene and the cameras of a render request; ValueError with the reason if it is bad."""
        scene = self.kept(request.scene_id).scene
        if request.projection not in ("orthographic", "perspective"):
            raise ValueError(f"projection must be 'orthographic' or 'perspective', got {request.projection!r}")
        if not request.view_poses:
            raise ValueError("no view poses given")
        if request.width == 0 or request.height == 0:
            raise ValueError(f"image size {request.width}x{request.height} is empty")
        pixels = len(request.view_poses) * request.width * request.height
        if pixels > self.max_render_pixels:
            raise ValueError(f"request of {pixels} pixels exceeds the limit of {self.max_render_pixels}")
        if not (np.isfinite(request.near_m) and np.isfinite(request.far_m) and 0 <= request.near_m < request.far_m):
            raise ValueError(f"need 0 <= near < far, got near {request.near_m} far {request.far_m}")
        poses = transforms_from_msgs(request.view_poses, "view pose")
        if request.projection == "orthographic":
            if not (np.isfinite(request.pixel_size_m) and request.pixel_size_m > 0):
                raise ValueError(f"orthographic views need a positive pixel_size_m, got {request.pixel_size_m}")
            views = [
                OrthographicView(
                    T, int(request.width), int(request.height), request.pixel_size_m, request.near_m, request.far_m
                )
                for T in poses
            ]
            return scene, "orthographic", views, None
        intrinsics = CameraIntrinsics(
            int(request.width), int(request.height), request.fx, request.fy, request.cx, request.cy
        )
        return scene, "perspective", poses, intrinsics

    def on_render(self, request: RenderViews.Request, response: RenderViews.Response) -> RenderViews.Response:
        t0 = time.perf_counter()
        try:
            scene, projection, cameras, intrinsics = self.parse_render(request)
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            self.get_logger().warning(f"render refused: {exc}")
            return response
        try:
            if projection == "orthographic":
                out = scene.render_orthographic(cameras, depth=self.depth_estimator)
            else:
                out = scene.render_perspective(
                    np.array(cameras), intrinsics, request.near_m, request.far_m, depth=self.depth_estimator
                )
        except Exception as exc:  # answer instead of leaving the caller waiting
            response.success, response.message = False, unexpected_failure(self.get_logger(), "render", exc)
            return response
        rgb = out.rgb_uint8()
        response.rgb = [rgb_to_msg(image, frame_id=request.scene_id) for image in rgb]
        response.depth = [depth_to_msg(depth, frame_id=request.scene_id) for depth in out.depth_m]
        del out, rgb
        release_freed_memory()
        response.render_s = time.perf_counter() - t0
        response.success = True
        response.message = (
            f"{len(response.rgb)} {projection} views of {request.width}x{request.height} in {response.render_s:.2f} s"
        )
        self.get_logger().info(f"render {request.scene_id}: {response.message}")
        return response


def main(args: list[str] | None = None) -> None:
    run_node(NerfNode, args, num_threads=3)


if __name__ == "__main__":
    main()
