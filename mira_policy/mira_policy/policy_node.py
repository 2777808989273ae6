"""Policy node: ``/mira/query_pick`` and ``/mira/query_place`` over the rendered view grid of a fitted scene.

A thin adapter over ``mira_policy.inference``: it renders the k x k orthographic grid through
``/mira/render_views`` (its own callback group, so the call can be made from inside a service
callback on the node's multi-threaded executor), runs the agent and converts the answer. The grid rendered
for a pick is kept per (scene id, k) for the place query. It answers ``success=false`` with the
reason when no checkpoint is loaded, the request is malformed, the scene is unknown to the NeRF
node, or the best score is below ``confidence_floor`` (read at every query, so it can be changed
at run time).
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node

from mira_common.cycle_failure import FailureReason
from mira_common.node_runner import run_node
from mira_common.request_errors import unexpected_failure
from mira_common.ros_conversions import pose_to_msg, rgb_to_msg, transform_from_msg
from mira_common.ros_views import render_arrays, render_request
from mira_common.service_call import ServiceError, ServiceUnavailable, call_service, create_client
from mira_common.torch_device import torch_device
from mira_common.views import MAX_GRID_K, PROJECTIONS, View, coarsened, view_grid
from mira_interfaces.srv import QueryPick, QueryPlace, RenderViews
from mira_policy.checkpoints import read_run_info, resolve_checkpoint, views_projection
from mira_policy.inference import Policy, PolicyAnswer, PreparedViews, heat_map


class QueryRefused(Exception):
    """A query the node answers with success=false, this message and ``reason``."""

    def __init__(self, message: str, reason: FailureReason = FailureReason.POLICY_REFUSED) -> None:
        super().__init__(message)
        self.reason = reason


class PolicyNode(Node):
    def __init__(self) -> None:
        super().__init__("policy_node")
        p = self.declare_parameter
        self.checkpoint = resolve_checkpoint(p("checkpoint", "").value)
        # A device that is not there stops the node at start with the reason (not a failed checkpoint load).
        self.torch_device = torch_device(p("device", "cpu").value)
        self.grid_k = int(p("grid_k", 11).value)
        self.view_width = int(p("view_width", 320).value)
        self.view_height = int(p("view_height", 160).value)
        self.pixel_size_m = float(p("pixel_size_m", 0.003125).value)
        self.max_tilt_rad = float(p("max_tilt_rad", math.pi / 4).value)
        # auto: the projection the checkpoint's demonstrations were rendered with (run.json)
        self.projection = str(p("projection", "auto").value)
        self.render_timeout_s = float(p("render_timeout_s", 600.0).value)
        self.cache_size = int(p("cache_size", 2).value)
        p("confidence_floor", 0.0)
        # the place between rotation bins and pixels (mira_policy.inference.refined_place_peak)
        self.refine_place = bool(p("refine_place", True).value)
        # The grid is rendered with this many times the pixel size, the search ranks its views on
        # those renders and renders at full size only the views that can still win (1: every view
        # at full size); pick_fine_views of them for the pick (mira_policy.inference).
        self.coarse_render_factor = int(p("coarse_render_factor", 1).value)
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
        self.policy: Policy | None = None
        self.load_error = "no checkpoint configured (parameter 'checkpoint' is empty)"
        if self.projection == "auto":
            info = (read_run_info(self.checkpoint) if self.checkpoint else None) or {}
            self.projection = views_projection(info)
        if self.projection not in PROJECTIONS:
            self.load_error = f"projection must be auto or one of {sorted(PROJECTIONS)}, got {self.projection!r}"
            self.get_logger().error(self.load_error)
        elif self.checkpoint:  # no model is loaded for a projection the node cannot render
            try:
                self.policy = Policy.from_checkpoint(
                    self.checkpoint, str(self.torch_device), self.refine_place, pick_fine_views
                )
            except (OSError, RuntimeError, KeyError, ValueError) as exc:
                self.load_error = f"checkpoint {self.checkpoint!r} could not be loaded: {exc}"
                self.get_logger().error(self.load_error)
        self.cache: OrderedDict[tuple[str, int], PreparedViews] = OrderedDict()
        self.cache_lock = threading.Lock()
        self.render_client = create_client(
            self, RenderViews, "/mira/render_views", callback_group=ReentrantCallbackGroup()
        )
        queries = MutuallyExclusiveCallbackGroup()  # one query at a time: the agent is not thread-safe
        self.create_service(QueryPick, "/mira/query_pick", self.on_query_pick, callback_group=queries)
        self.create_service(QueryPlace, "/mira/query_place", self.on_query_place, callback_group=queries)
        model = f"model step {self.policy.step} from {self.checkpoint}" if self.policy else "NO MODEL"
        refined = ", place refined between rotation bins and pixels" if self.refine_place else ""
        self.get_logger().info(
            f"policy node ready: {model}, grid {self.grid_k}x{self.grid_k} {self.projection}{refined}"
        )

    @property
    def confidence_floor(self) -> float:
        return float(self.get_parameter("confidence_floor").value)

    # -- views -------------------------------------------------------------------------------
    def grid(self, k: int) -> list[View]:
        return view_grid(
            k=k,
            max_tilt_rad=self.max_tilt_rad,
            projection=self.projection,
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

    def render_grid(self, scene_id: str, k: int) -> tuple[PreparedViews, float]:
        """The grid's prepared views (coarse ones with ``coarse_render_factor``), and the NeRF
        node's time for the request; the rest of the call is the transfer and this node's
        conversion and inputs."""
        assert self.policy is not None
        views = self.grid(k)
        factor = self.coarse_render_factor
        if factor > 1:
            rgb, depth, nerf_s = self.render_views(scene_id, [coarsened(view, factor) for view in views])

            def render_full(indices: list[int]) -> tuple[np.ndarray, np.ndarray]:
                rgb_full, depth_full, _ = self.render_views(scene_id, [views[i] for i in indices])
                return rgb_full, depth_full

            prepared = self.policy.prepare_coarse(rgb, depth, views, factor, render_full)
        else:
            rgb, depth, nerf_s = self.render_views(scene_id, views)
            prepared = self.policy.prepare(rgb, depth, views)
        with self.cache_lock:
            self.cache[(scene_id, k)] = prepared
            self.cache.move_to_end((scene_id, k))
            while len(self.cache) > self.cache_size:
                self.cache.popitem(last=False)
        return prepared, nerf_s

    def check_request(self, scene_id: str, k_requested: int) -> int:
        if self.policy is None:
            raise QueryRefused(f"no model loaded: {self.load_error}")
        if not scene_id:
            raise QueryRefused("empty scene id")
        k = int(k_requested) or self.grid_k
        if not 1 <= k <= MAX_GRID_K:
            raise QueryRefused(f"view_grid_size {k} outside 1..{MAX_GRID_K}")
        return k

    def check_pick(self, request: QueryPlace.Request, k: int) -> None:
        """The pick a place query is conditioned on, checked before any render."""
        views = self.grid(k)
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
    def on_query_pick(self, request: QueryPick.Request, response: QueryPick.Response) -> QueryPick.Response:
        t0 = time.perf_counter()
        try:
            k = self.check_request(request.scene_id, request.view_grid_size)
            prepared, nerf_s = self.render_grid(request.scene_id, k)
            t1 = time.perf_counter()
            filled_s = prepared.fill_s
            answer = self.policy.pick(prepared)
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
            f"pick in view {answer.view_index} at ({answer.u}, {answer.v}), p = {answer.score:.3g}; "
            f"render {response.render_s:.1f} s (NeRF node {nerf_s:.1f} s for the grid), "
            f"policy {response.inference_s:.1f} s"
        )
        self.get_logger().info(f"query_pick {request.scene_id}: {response.message}")
        return response

    def on_query_place(self, request: QueryPlace.Request, response: QueryPlace.Response) -> QueryPlace.Response:
        t0 = time.perf_counter()
        try:
            k = self.check_request(request.scene_id, request.view_grid_size)
            self.check_pick(request, k)
            with self.cache_lock:
                prepared = self.cache.get((request.scene_id, k))
            rendered = prepared is None
            if prepared is None:
                prepared, _ = self.render_grid(request.scene_id, k)
            t1 = time.perf_counter()
            filled_s = prepared.fill_s
            answer = self.policy.place(prepared, int(request.pick_view_index), int(request.pick_u), int(request.pick_v))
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
            f"place in view {answer.view_index} at ({answer.u}, {answer.v}), rotation "
            f"{math.degrees(answer.angle_rad):.0f} deg, p = {answer.score:.3g}; "
            f"{'render' if rendered else 'cached views'} {t1 - t0:.1f} s, policy {time.perf_counter() - t1:.1f} s"
        )
        self.get_logger().info(f"query_place {request.scene_id}: {response.message}")
        return response


def main(args: list[str] | None = None) -> None:
    run_node(PolicyNode, args, num_threads=3)


if __name__ == "__main__":
    main()
