"""Policy node: ``/mira/query_pick`` and ``/mira/query_place`` over the rendered view grid of a fitted scene.

A thin adapter over ``mira_policy.inference``: it renders the k x k view grid (orthographic, or
perspective for a model trained on such views) through
``/mira/render_views`` (its own callback group, so the call can be made from inside a service
callback on the node's multi-threaded executor), runs the agent and converts the answer. The grid rendered
for a pick is kept per (task, scene id, k) for the place query. It serves one checkpoint per task:
``checkpoint`` is the model of ``task``, served when a query names no task, and each
``task_checkpoints`` entry ``TASK=PATH`` adds one. It answers ``success=false`` with the reason
when the query's task has no model or its checkpoint did not load, the request is malformed, the
scene is unknown to the NeRF node, or the best score is below ``confidence_floor`` (read at every
query, so it can be changed at run time).
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from pathlib import Path

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from mira_common.cycle_failure import FailureReason
from mira_common.data_dir import PathRefused, cell_data_dir, confined_path
from mira_common.driver_state import LATCHED
from mira_common.node_runner import run_node
from mira_common.request_errors import unexpected_failure
from mira_common.ros_conversions import pose_to_msg, rgb_to_msg, transform_from_msg
from mira_common.ros_views import render_arrays, render_request
from mira_common.served_models import POLICY_MODELS_TOPIC, ServedModels, task_label, task_name_problem
from mira_common.service_call import ServiceError, ServiceUnavailable, call_service, create_client
from mira_common.torch_device import torch_device
from mira_common.views import MAX_GRID_K, View, coarsened, orthographic_view, view_grid
from mira_interfaces.srv import PixelToPose, QueryPick, QueryPlace, RenderViews, SetTaskModel
from mira_policy.checkpoints import repository_root, resolve_checkpoint
from mira_policy.inference import PolicyAnswer, PreparedViews, heat_map, tip_pose_at_pixel
from mira_policy.task_models import ModelLoader, TaskModel, checkpoint_file_problem, parse_task_checkpoints


class QueryRefused(Exception):
    """A query the node answers with success=false, this message and ``reason``."""

    def __init__(self, message: str, reason: FailureReason = FailureReason.POLICY_REFUSED) -> None:
        super().__init__(message)
        self.reason = reason


class PolicyNode(Node):
    def __init__(self) -> None:
        super().__init__("policy_node")
        p = self.declare_parameter
        self.default_task = str(p("task", "block-insertion").value)
        self.data_dir = cell_data_dir(p("data_dir", "").value)  # where /mira/set_task_model may read
        self.checkpoint = resolve_checkpoint(p("checkpoint", "").value)
        task_checkpoints = p("task_checkpoints", Parameter.Type.STRING_ARRAY).value
        # A device that is not there stops the node at start with the reason (not a failed checkpoint load).
        self.torch_device = torch_device(p("device", "cpu").value)
        self.grid_k = int(p("grid_k", 11).value)
        self.view_width = int(p("view_width", 320).value)
        self.view_height = int(p("view_height", 160).value)
        self.pixel_size_m = float(p("pixel_size_m", 0.003125).value)
        self.max_tilt_rad = float(p("max_tilt_rad", math.pi / 4).value)
        self.render_timeout_s = float(p("render_timeout_s", 600.0).value)
        self.cache_size = int(p("cache_size", 2).value)
        p("confidence_floor", 0.0)
        # the place between rotation bins and pixels (mira_policy.inference.refined_place_peak)
        self.refine_place = bool(p("refine_place", True).value)
        # The grid is rendered with this many times the pixel size, the search ranks its views on
        # those renders and renders at full size only the views that can still win (1: every view
        # at full size); pick_fine_views of them for the pick (mira_policy.inference).
        self.coarse_render_factor = int(p("coarse_render_factor", 2).value)
        pick_fine_views = int(p("pick_fine_views", 12).value)
        if (
            self.coarse_render_factor < 1
            or self.view_width % self.coarse_render_factor
            or self.view_height % self.coarse_render_factor
        ):
            raise ValueError(
                f"coarse_render_factor {self.coarse_render_factor} must be >= 1 and divide the view size "
                f"{self.view_width}x{self.view_height}"
            )
        self.loader = ModelLoader(
            str(self.torch_device), self.refine_place, pick_fine_views, p("projection", "auto").value
        )
        extra, problems = parse_task_checkpoints(task_checkpoints)
        for problem in problems:  # the other entries are served
            self.get_logger().error(problem)
        self.models_pub = self.create_publisher(String, POLICY_MODELS_TOPIC, LATCHED)
        self.models_lock = threading.Lock()  # one switch at a time
        self.staged: dict[str, TaskModel] = {}  # loaded by /mira/set_task_model for the switch it asks
        self.models = self.loader.load_all(self.served_checkpoints(self.checkpoint, extra))
        for model in self.models.values():
            if model.policy is None:
                self.get_logger().error(f"task {model.task}: {model.load_error}")
        self.publish_models()
        # The models can be switched at run time (the console's model switch): entries are checked
        # before they are taken; then what changed is loaded.
        self.add_on_set_parameters_callback(self.check_model_parameters)
        self.add_post_set_parameters_callback(self.reload_models)
        self.cache: OrderedDict[tuple[str, str, str, int], PreparedViews] = OrderedDict()
        self.cache_lock = threading.Lock()
        self.render_client = create_client(
            self, RenderViews, "/mira/render_views", callback_group=ReentrantCallbackGroup()
        )
        queries = MutuallyExclusiveCallbackGroup()  # one query at a time: the agent is not thread-safe
        self.create_service(QueryPick, "/mira/query_pick", self.on_query_pick, callback_group=queries)
        self.create_service(QueryPlace, "/mira/query_place", self.on_query_place, callback_group=queries)
        self.create_service(SetTaskModel, "/mira/set_task_model", self.on_set_task_model, callback_group=queries)
        self.create_service(PixelToPose, "/mira/pixel_to_pose", self.on_pixel_to_pose, callback_group=queries)
        models = "; ".join(model.describe() for model in self.models.values())
        refined = ", place refined between rotation bins and pixels" if self.refine_place else ""
        self.get_logger().info(
            f"policy node ready: {models}; default task {self.default_task}, grid {self.grid_k}x{self.grid_k}{refined}"
        )

    def served_checkpoints(self, checkpoint: str, extra: dict[str, str]) -> dict[str, str]:
        """task -> checkpoint: the default task's ``checkpoint`` and the other tasks' entries."""
        if self.default_task in extra:
            self.get_logger().error(self.default_task_entry_problem())
        return {
            **{task: path for task, path in extra.items() if task != self.default_task},
            self.default_task: checkpoint,
        }

    def default_task_entry_problem(self) -> str:
        return f"task_checkpoints names the default task {self.default_task!r}: its model is 'checkpoint'"

    def task_checkpoint_entries(self) -> list[str]:
        return list(self.get_parameter_or("task_checkpoints").value or [])  # unset: none

    def check_model_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        problems = []
        for parameter in parameters:
            if parameter.name == "task_checkpoints":
                entries, problems = parse_task_checkpoints(list(parameter.value or []))
                if self.default_task in entries:
                    problems.append(self.default_task_entry_problem())
                problems += [p for path in entries.values() if (p := checkpoint_file_problem(path, "task_checkpoints"))]
            elif parameter.name == "checkpoint" and parameter.value:
                problems += [p for p in [checkpoint_file_problem(str(parameter.value), "checkpoint")] if p]
            elif parameter.name == "task":
                problems.append("task is read at start only")
        return SetParametersResult(successful=not problems, reason="; ".join(problems))

    def reload_models(self, parameters: list[Parameter]) -> None:
        if not {parameter.name for parameter in parameters} & {"checkpoint", "task_checkpoints"}:
            return
        with self.models_lock:
            try:
                self.checkpoint = resolve_checkpoint(self.get_parameter("checkpoint").value)
                extra, _ = parse_task_checkpoints(self.task_checkpoint_entries())  # checked before they were set
                wanted = self.served_checkpoints(self.checkpoint, extra)
                self.models = self.loader.load_all(wanted, self.models, self.staged)
            except Exception as exc:  # a parameter service must not take the node down: keep what is served
                unexpected_failure(self.get_logger(), "switching models", exc)
                return
            finally:
                self.staged = {}
            self.publish_models()
        self.get_logger().info("models now: " + "; ".join(model.describe() for model in self.models.values()))

    def publish_models(self) -> None:
        served = ServedModels(self.default_task, {task: model.record() for task, model in self.models.items()})
        self.models_pub.publish(served.to_msg())

    @property
    def confidence_floor(self) -> float:
        return float(self.get_parameter("confidence_floor").value)

    # -- views -------------------------------------------------------------------------------
    def grid(self, k: int, projection: str) -> list[View]:
        return view_grid(
            k=k,
            max_tilt_rad=self.max_tilt_rad,
            projection=projection,
            width=self.view_width,
            height=self.view_height,
            pixel_size_m=self.pixel_size_m,
        )

    def render_views(self, scene_id: str, views: list[View]) -> tuple[np.ndarray, np.ndarray, float]:
        """RGB and depth of ``views`` from the NeRF node, and its time for the request (render and
        image messages); QueryRefused with the reason when it fails."""
        try:
            response = call_service(self.render_client, render_request(scene_id, views), self.render_timeout_s, 5.0)
        except ServiceError as exc:
            reason = FailureReason.NODE_LEFT if isinstance(exc, ServiceUnavailable) else FailureReason.NO_ANSWER
            raise QueryRefused(f"rendering failed: {exc}", reason) from None
        if not response.success:
            raise QueryRefused(f"rendering refused: {response.message}")
        return (*render_arrays(response, len(views)), float(response.render_s))

    def render_grid(self, model: TaskModel, scene_id: str, k: int) -> tuple[PreparedViews, float]:
        """The grid's prepared views for ``model`` (coarse ones with ``coarse_render_factor``), and
        the NeRF node's time for the request; the rest of the call is the transfer and this node's
        conversion and inputs."""
        policy = model.policy
        assert policy is not None
        views = self.grid(k, model.projection)
        factor = self.coarse_render_factor
        if factor > 1:
            rgb, depth, nerf_s = self.render_views(scene_id, [coarsened(view, factor) for view in views])

            def render_full(indices: list[int]) -> tuple[np.ndarray, np.ndarray]:
                rgb_full, depth_full, _ = self.render_views(scene_id, [views[i] for i in indices])
                return rgb_full, depth_full

            prepared = policy.prepare_coarse(rgb, depth, views, factor, render_full)
        else:
            rgb, depth, nerf_s = self.render_views(scene_id, views)
            prepared = policy.prepare(rgb, depth, views)
        key = self.cache_key(model, scene_id, k)
        with self.cache_lock:
            self.cache[key] = prepared
            self.cache.move_to_end(key)
            while len(self.cache) > self.cache_size:
                self.cache.popitem(last=False)
        return prepared, nerf_s

    @staticmethod
    def cache_key(model: TaskModel, scene_id: str, k: int) -> tuple[str, str, str, int]:
        """A grid prepared for one model is never another's: the key names the model's file."""
        return (model.task, model.sha256, scene_id, k)

    def check_request(self, task: str, scene_id: str, k_requested: int) -> tuple[TaskModel, int]:
        """The model of the query's task (empty: the default task) and the grid size, or QueryRefused."""
        if task and (problem := task_name_problem(task)):
            raise QueryRefused(problem)
        model = self.models.get(task or self.default_task)
        if model is None:
            raise QueryRefused(
                f"task {task_label(task)} has no model here: this node serves {sorted(self.models)} "
                "(parameters 'task', 'checkpoint' and 'task_checkpoints')"
            )
        if model.policy is None:
            raise QueryRefused(f"no model loaded for task {model.task}: {model.load_error}")
        if not scene_id:
            raise QueryRefused("empty scene id")
        k = int(k_requested) or self.grid_k
        if not 1 <= k <= MAX_GRID_K:
            raise QueryRefused(f"view_grid_size {k} outside 1..{MAX_GRID_K}")
        return model, k

    def check_pick(self, request: QueryPlace.Request, model: TaskModel, k: int) -> None:
        """The pick a place query is conditioned on, checked before any render."""
        views = self.grid(k, model.projection)
        if request.pick_view_index >= len(views):
            raise QueryRefused(f"pick_view_index {request.pick_view_index} outside the {len(views)} views of the grid")
        view = views[request.pick_view_index]
        if request.pick_u >= view.width or request.pick_v >= view.height:
            raise QueryRefused(
                f"pick_u, pick_v ({request.pick_u}, {request.pick_v}) outside the {view.width}x{view.height} view"
            )
        try:
            transform_from_msg(request.pick_pose)
        except ValueError as exc:
            raise QueryRefused(f"pick_pose: {exc}") from None

    def check_score(self, what: str, answer: PolicyAnswer) -> None:
        floor = self.confidence_floor
        if not answer.score >= floor:
            raise QueryRefused(f"no {what} scores above the confidence floor {floor:g} (best {answer.score:.3g})")

    def fill(self, response, answer: PolicyAnswer, prepared: PreparedViews) -> None:
        response.score = answer.score
        response.view_index = answer.view_index
        response.u, response.v = answer.u, answer.v
        response.value_map = rgb_to_msg(heat_map(answer.value_map, (answer.u, answer.v)), frame_id="view")
        response.view_rgb = rgb_to_msg(prepared.rgb[answer.view_index], frame_id="view")

    # -- services ----------------------------------------------------------------------------
    def model_file(self, requested: str) -> Path:
        """``requested`` inside the cell's data directory or the shipped checkpoints; PathRefused otherwise."""
        try:
            return confined_path(requested, self.data_dir, "checkpoint")
        except PathRefused as refused:
            shipped = repository_root() / "checkpoints"
            if Path(requested).is_absolute() and shipped.is_dir():
                try:
                    return confined_path(requested, shipped, "checkpoint")
                except PathRefused:
                    pass
            raise refused from None

    def on_set_task_model(self, request: SetTaskModel.Request, response: SetTaskModel.Response):
        try:
            return self.set_task_model(request, response)
        except Exception as exc:  # answer instead of leaving the caller waiting
            response.success, response.message = False, unexpected_failure(self.get_logger(), "set_task_model", exc)
            return response

    def set_task_model(self, request: SetTaskModel.Request, response: SetTaskModel.Response):
        task = request.task or self.default_task
        problem = task_name_problem(task)
        try:
            path = None if problem else self.model_file(request.checkpoint)
        except PathRefused as exc:
            problem = f"{exc} (or a shipped model under checkpoints/)"
        if problem is None:
            problem = checkpoint_file_problem(str(path), "checkpoint")
        if problem is not None:
            response.success, response.message = False, problem
            return response
        model = self.loader.load(task, str(path))  # before anything changes: a bad file leaves the old model
        if model.policy is None:
            response.success, response.message = False, f"task {task}: {model.load_error}"
            return response
        if task == self.default_task:
            update = Parameter("checkpoint", Parameter.Type.STRING, str(path))
        else:
            entries, _ = parse_task_checkpoints(self.task_checkpoint_entries())
            entries[task] = str(path)
            value = [f"{name}={checkpoint}" for name, checkpoint in entries.items()]
            update = Parameter("task_checkpoints", Parameter.Type.STRING_ARRAY, value)
        with self.models_lock:
            self.staged = {task: model}
        result = self.set_parameters([update])[0]  # the parameters say what is served; reload_models swaps it in
        served = self.models.get(task)
        response.success = result.successful and served is model
        response.message = model.describe() if response.success else (result.reason or "the switch did not take")
        return response

    def on_query_pick(self, request: QueryPick.Request, response: QueryPick.Response) -> QueryPick.Response:
        t0 = time.perf_counter()
        try:
            model, k = self.check_request(request.task, request.scene_id, request.view_grid_size)
            prepared, nerf_s = self.render_grid(model, request.scene_id, k)
            t1 = time.perf_counter()
            filled_s = prepared.fill_s
            answer = model.policy.pick(prepared)
            self.check_score("pick", answer)
            fill_s = prepared.fill_s - filled_s  # full-size renders of the views that could win
        except (QueryRefused, ValueError) as exc:
            response.success, response.message = False, str(exc)
            response.failure_reason = getattr(exc, "reason", FailureReason.POLICY_REFUSED)
            self.get_logger().warning(f"query_pick refused: {exc}")
            return response
        except Exception as exc:  # answer instead of leaving the caller waiting
            response.success, response.message = False, unexpected_failure(self.get_logger(), "query_pick", exc)
            return response
        self.fill(response, answer, prepared)
        view = prepared.views[answer.view_index]
        response.pick_pose = pose_to_msg(answer.T_base_tip)
        response.view_roll_rad, response.view_pitch_rad = view.roll_rad, view.pitch_rad
        response.success = True
        response.render_s = t1 - t0 + fill_s
        response.inference_s = time.perf_counter() - t1 - fill_s
        response.message = (
            f"{model.task} pick in view {answer.view_index} at ({answer.u}, {answer.v}), p = {answer.score:.3g}; "
            f"render {response.render_s:.1f} s (NeRF node {nerf_s:.1f} s for the grid), "
            f"policy {response.inference_s:.1f} s"
        )
        self.get_logger().info(f"query_pick {request.scene_id}: {response.message}")
        return response

    def on_query_place(self, request: QueryPlace.Request, response: QueryPlace.Response) -> QueryPlace.Response:
        t0 = time.perf_counter()
        try:
            model, k = self.check_request(request.task, request.scene_id, request.view_grid_size)
            self.check_pick(request, model, k)
            with self.cache_lock:
                prepared = self.cache.get(self.cache_key(model, request.scene_id, k))
            rendered = prepared is None
            if prepared is None:
                prepared, _ = self.render_grid(model, request.scene_id, k)
            t1 = time.perf_counter()
            filled_s = prepared.fill_s
            answer = model.policy.place(
                prepared, int(request.pick_view_index), int(request.pick_u), int(request.pick_v)
            )
            self.check_score("place", answer)
            fill_s = prepared.fill_s - filled_s
        except (QueryRefused, ValueError) as exc:
            response.success, response.message = False, str(exc)
            response.failure_reason = getattr(exc, "reason", FailureReason.POLICY_REFUSED)
            self.get_logger().warning(f"query_place refused: {exc}")
            return response
        except Exception as exc:  # answer instead of leaving the caller waiting
            response.success, response.message = False, unexpected_failure(self.get_logger(), "query_place", exc)
            return response
        self.fill(response, answer, prepared)
        response.place_pose = pose_to_msg(answer.T_base_tip)
        view = prepared.views[answer.view_index]
        response.view_roll_rad, response.view_pitch_rad = view.roll_rad, view.pitch_rad
        response.rotation_rad = answer.angle_rad
        response.success = True
        response.render_s = ((t1 - t0) if rendered else 0.0) + fill_s
        response.inference_s = time.perf_counter() - t1 - fill_s
        response.message = (
            f"{model.task} place in view {answer.view_index} at ({answer.u}, {answer.v}), rotation "
            f"{math.degrees(answer.angle_rad):.0f} deg, p = {answer.score:.3g}; "
            f"{'render' if rendered else 'cached views'} {t1 - t0:.1f} s, policy {time.perf_counter() - t1:.1f} s"
        )
        self.get_logger().info(f"query_place {request.scene_id}: {response.message}")
        return response

    def on_pixel_to_pose(self, request: PixelToPose.Request, response: PixelToPose.Response) -> PixelToPose.Response:
        try:
            if request.task and (problem := task_name_problem(request.task)):
                raise QueryRefused(problem)
            if request.kind not in ("pick", "place"):
                raise QueryRefused(f"kind must be 'pick' or 'place', got {request.kind!r}")
            if not request.scene_id:
                raise QueryRefused("empty scene id")
            numbers = ("view_roll_rad", "view_pitch_rad", "u", "v", "angle_rad")
            if not all(math.isfinite(getattr(request, name)) for name in numbers):
                raise QueryRefused(f"{', '.join(numbers)} must be finite numbers")
            if max(abs(request.view_roll_rad), abs(request.view_pitch_rad)) > self.max_tilt_rad + 1e-9:
                raise QueryRefused(f"view roll and pitch must be within +-{math.degrees(self.max_tilt_rad):.0f} deg")
            if not (-0.5 <= request.u < self.view_width - 0.5 and -0.5 <= request.v < self.view_height - 0.5):
                raise QueryRefused(
                    f"pixel ({request.u:.1f}, {request.v:.1f}) outside the {self.view_width}x{self.view_height} view"
                )
            # A task without a model yet (one being taught) has no learned offset: the surface itself.
            model = self.models.get(request.task or self.default_task)
            policy = None if model is None else model.policy
            offset_m = (
                0.0 if policy is None else (policy.pick_offset_m if request.kind == "pick" else policy.place_offset_m)
            )
            view = orthographic_view(
                request.view_roll_rad,
                request.view_pitch_rad,
                width=self.view_width,
                height=self.view_height,
                pixel_size_m=self.pixel_size_m,
            )
            _rgb, depth, _ = self.render_views(request.scene_id, [view])
            T, surface_m = tip_pose_at_pixel(
                view, depth[0], request.u, request.v, request.kind, offset_m, request.angle_rad
            )
        except (QueryRefused, ValueError) as exc:
            response.success, response.message = False, str(exc)
            self.get_logger().warning(f"pixel_to_pose refused: {exc}")
            return response
        except Exception as exc:  # answer instead of leaving the caller waiting
            response.success, response.message = False, unexpected_failure(self.get_logger(), "pixel_to_pose", exc)
            return response
        response.tip_pose = pose_to_msg(T)
        response.surface_depth_m, response.offset_m = surface_m, offset_m
        response.success = True
        x, y, z = T[:3, 3]
        response.message = (
            f"{request.kind} tip at ({x:.3f}, {y:.3f}, {z:.3f}) m, {1e3 * offset_m:.1f} mm in front of the "
            f"surface at {surface_m:.3f} m along the view's ray"
        )
        if policy is None:  # a task being taught before it has a model: say so, the operator checks it
            response.message += (
                f"; task {task_label(request.task or self.default_task)} has no model here, so no learned "
                "surface offset: the tip is on the rendered surface"
            )
        return response


def main(args: list[str] | None = None) -> None:
    run_node(PolicyNode, args, num_threads=3)


if __name__ == "__main__":
    main()
