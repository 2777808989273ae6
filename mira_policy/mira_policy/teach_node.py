"""Teach node: demonstrations taught by a person, on any cell, with no oracle.

    /mira/teach_scene            (TeachScene action) capture, fit with the cycle's fit, pin the scene
    /mira/record_demonstration   (RecordDemonstration) render the demonstration's views and store the episode
    /mira/abandon_scene          (AbandonScene) let a prepared scene go unrecorded
    /mira/delete_demonstration   (DeleteDemonstration) delete one episode of a dataset

A scene being taught stays pinned in the NeRF node (``/mira/pin_scene``) and its capture set is kept
here, at most ``max_scenes`` at a time, until it is recorded or abandoned. The poses to record come
from the person: clicks on rendered views turned into poses by the policy node's
``/mira/pixel_to_pose``, or the arm moved by hand (freedrive). The episode is made as
``collect_demos`` makes one (``mira_policy.recording``) and written atomically under
``<cell data>/demos/<dataset>``, where ``ros2 run mira_policy train --data`` takes it.
"""

from __future__ import annotations

import datetime
import secrets
import shutil
import threading
import time
from dataclasses import dataclass

import numpy as np
from rclpy.action import ActionServer, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node

from mira_common.action_call import ActionServerGone, ActionServerUnavailable, run_action
from mira_common.capture_set import CaptureSet
from mira_common.data_dir import PathRefused, cell_data_dir, confined_path
from mira_common.fit_beside_capture import FitBesideCapture, new_stream_id
from mira_common.fit_budget import fit_budget_problems
from mira_common.node_runner import FINISHED_GOAL_KEPT_S, finish_goal, run_node
from mira_common.request_errors import unexpected_failure
from mira_common.ros_conversions import capture_set_from_msg, transform_from_msg
from mira_common.ros_views import render_arrays, render_request
from mira_common.served_models import task_name_problem
from mira_common.service_call import ServiceError, call_service, create_client
from mira_interfaces.action import Capture, FitScene, TeachScene
from mira_interfaces.srv import AbandonScene, DeleteDemonstration, PinScene, RecordDemonstration, RenderViews
from mira_policy.episodes import EPISODE_FILE, TAUGHT_METHODS, is_episode_name, write_episode
from mira_policy.recording import DEMO_NEGATIVE_VIEWS, LabelsOutsideViews, demonstration_episode, demonstration_views

MAX_NAME_CHARS = 80


class TeachingRefused(Exception):
    """A teaching request answered with success=false and this message."""


@dataclass
class SceneToTeach:
    capture: CaptureSet
    info: dict  # the fit's statistics and times, kept in the episode


def dataset_problem(name: str) -> str | None:
    """Why ``name`` cannot name a dataset directory (the task names' alphabet), or None."""
    if task_name_problem(name) is None and name not in (".", ".."):
        return None
    return f"dataset {name[:MAX_NAME_CHARS]!r} is not a dataset name (letters, digits, '-', '_' and '.', at most 64)"


class TeachNode(Node):
    def __init__(self) -> None:
        super().__init__("teach_node")
        p = self.declare_parameter
        self.data_dir = cell_data_dir(p("data_dir", "").value)
        self.grid_k = int(p("grid_k", 11).value)
        self.negatives = int(p("negatives", DEMO_NEGATIVE_VIEWS).value)
        self.projection = str(p("projection", "orthographic").value)
        self.max_scenes = int(p("max_scenes", 2).value)
        self.capture_timeout_s = float(p("capture_timeout_s", 600.0).value)
        self.fit_timeout_s = float(p("fit_timeout_s", 1200.0).value)
        self.render_timeout_s = float(p("render_timeout_s", 600.0).value)
        self.fit_while_capturing = bool(p("fit_while_capturing", True).value)
        self.scenes: dict[str, SceneToTeach] = {}
        self.lock = threading.Lock()
        self.preparing = False  # one capture and fit at a time (reserved when a goal is accepted)
        clients = ReentrantCallbackGroup()
        self.pin_client = create_client(self, PinScene, "/mira/pin_scene", callback_group=clients)
        self.render_client = create_client(self, RenderViews, "/mira/render_views", callback_group=clients)
        ActionServer(
            self,
            TeachScene,
            "/mira/teach_scene",
            execute_callback=self.execute_teach_scene,
            goal_callback=self.on_teach_goal,
            callback_group=ReentrantCallbackGroup(),
            result_timeout=FINISHED_GOAL_KEPT_S,
        )
        requests = MutuallyExclusiveCallbackGroup()  # records, abandons and deletes one at a time
        self.create_service(RecordDemonstration, "/mira/record_demonstration", self.on_record, callback_group=requests)
        self.create_service(AbandonScene, "/mira/abandon_scene", self.on_abandon, callback_group=requests)
        self.create_service(DeleteDemonstration, "/mira/delete_demonstration", self.on_delete, callback_group=requests)
        self.get_logger().info(
            f"teach node ready: datasets under {self.data_dir / 'demos'}, {self.negatives} negative views "
            f"of the {self.grid_k}x{self.grid_k} grid, at most {self.max_scenes} scenes being taught"
        )

    # -- preparing a scene ---------------------------------------------------------------------
    def on_teach_goal(self, _goal: TeachScene.Goal) -> GoalResponse:
        with self.lock:
            if self.preparing:
                self.get_logger().warning("teach_scene refused: a scene is being prepared already")
                return GoalResponse.REJECT
            self.preparing = True
        return GoalResponse.ACCEPT

    def execute_teach_scene(self, goal_handle) -> TeachScene.Result:
        result = TeachScene.Result()
        try:
            self.prepare(goal_handle, result)
        except TeachingRefused as exc:
            result.success, result.message = False, str(exc)
        except Exception as exc:  # answer instead of leaving the caller waiting
            result.success, result.message = False, unexpected_failure(self.get_logger(), "teach_scene", exc)
        finally:
            with self.lock:
                self.preparing = False
        if result.success:  # one call site per severity: rclpy refuses a site whose severity changes
            self.get_logger().info(f"teach_scene: {result.message}")
        else:
            self.get_logger().warning(f"teach_scene: {result.message}")
        finish_goal(goal_handle, result.success)
        return result

    def prepare(self, goal_handle, result: TeachScene.Result) -> None:
        problems = fit_budget_problems(0.0, goal_handle.request.fit_max_iterations, prefix="fit_")
        if problems:  # before anything moves
            raise TeachingRefused("; ".join(problems))
        with self.lock:
            held = list(self.scenes)
        if len(held) >= self.max_scenes:
            raise TeachingRefused(
                f"{len(held)} scenes are being taught ({', '.join(held)}): record or abandon one first"
            )
        if not held:  # pins the NeRF node holds now are orphans of a teach node that stopped
            released = self.call(self.pin_client, PinScene.Request(scene_id="", pinned=False), 10.0, "pin_scene")
            if not released.success:
                raise TeachingRefused(f"the NeRF node did not release old pins: {released.message}")

        def feedback(stage: str, progress: float, detail: str = "", iteration: int = 0, psnr_db: float = 0.0) -> None:
            goal_handle.publish_feedback(
                TeachScene.Feedback(
                    stage=stage, progress=progress, detail=detail, fit_iteration=iteration, fit_psnr_db=psnr_db
                )
            )

        # The fit starts while the views land, as the kit cycle's does (``fit_while_capturing``).
        stream_id = new_stream_id(self.get_name()) if self.fit_while_capturing else ""
        capture_done = threading.Event()
        fit_handles: list = []

        def fit_feedback(fb: FitScene.Feedback) -> None:
            if capture_done.is_set():  # until then the capture's feedback is the goal's
                detail = f"iteration {fb.iteration}, PSNR {fb.psnr_db:.1f} dB"
                feedback("fitting", fb.progress, detail, fb.iteration, fb.psnr_db)

        def fit(capture_set=None) -> FitScene.Result:
            goal = FitScene.Goal(max_iterations=goal_handle.request.fit_max_iterations, stream_id=stream_id)
            if capture_set is not None:
                goal.capture_set = capture_set
            return self.sub_action(
                FitScene, "/mira/fit_scene", goal, self.fit_timeout_s, fit_feedback, on_accepted=fit_handles.append
            )

        def cancel_fit() -> None:
            for handle in list(fit_handles):
                handle.cancel_goal_async()

        fitter = FitBesideCapture(fit, cancel_fit).start() if stream_id else None
        t0 = time.monotonic()
        feedback("capturing", 0.0)
        try:
            capture = self.sub_action(
                Capture,
                "/mira/capture",
                Capture.Goal(stream_id=stream_id),
                self.capture_timeout_s,
                lambda fb: feedback(
                    "capturing", fb.views_done / max(1, fb.views_total), f"{fb.views_done}/{fb.views_total}"
                ),
            )
        except TeachingRefused:
            if fitter is not None:
                fitter.abandon()
            raise
        result.capture_s = time.monotonic() - t0
        result.capture_views = len(capture.capture_set.images)
        capture_done.set()
        t0 = time.monotonic()
        feedback("fitting", 0.0)
        fitted = fit(capture.capture_set) if fitter is None else fitter.result()
        result.fit_s = time.monotonic() - t0  # the fit after the capture
        pinned = self.call(self.pin_client, PinScene.Request(scene_id=fitted.scene_id, pinned=True), 10.0, "pin_scene")
        if not pinned.success:
            raise TeachingRefused(f"the NeRF node did not pin {fitted.scene_id}: {pinned.message}")
        info = {
            "scene_id": fitted.scene_id,
            "fit_message": fitted.message,
            "fit_psnr_db": fitted.final_psnr_db,
            "fit_iterations": fitted.iterations,
            "capture_views": result.capture_views,
            "times_s": {
                "capture_s": round(result.capture_s, 2),
                "fit_s": round(result.fit_s, 2),
                "fit_during_capture_s": round(fitted.while_capturing_s, 2),
            },
        }
        with self.lock:
            self.scenes[fitted.scene_id] = SceneToTeach(capture_set_from_msg(capture.capture_set), info)
        feedback("done", 1.0)
        result.success, result.scene_id = True, fitted.scene_id
        result.fit_iterations, result.fit_psnr_db = fitted.iterations, fitted.final_psnr_db
        result.message = (
            f"{fitted.scene_id} ready to teach: {result.capture_views} views in {result.capture_s:.0f} s, "
            f"fit {fitted.iterations} iterations ({fitted.final_psnr_db:.1f} dB) in {result.fit_s:.0f} s after it"
            + (f" and {fitted.while_capturing_s:.0f} s while capturing" if fitted.while_capturing_s else "")
        )

    def sub_action(self, action_type, name: str, goal, timeout_s: float, on_feedback, on_accepted=None):
        try:
            outcome = run_action(
                self, action_type, name, goal, timeout_s, lambda fb, _h: on_feedback(fb), on_accepted=on_accepted
            )
        except (ActionServerGone, ActionServerUnavailable, TimeoutError) as exc:
            raise TeachingRefused(f"{name}: {exc}") from None
        if not outcome.accepted:
            raise TeachingRefused(f"{name} refused the goal (busy?)")
        if not outcome.result.success:
            raise TeachingRefused(f"{name}: {outcome.result.message}")
        return outcome.result

    @staticmethod
    def call(client, request, timeout_s: float, what: str):
        try:
            return call_service(client, request, timeout_s=timeout_s, wait_for_service_s=5.0)
        except ServiceError as exc:
            raise TeachingRefused(f"{what}: {exc}") from None

    def release(self, scene_id: str) -> str:
        """Forget a scene being taught and unpin it; a note when the NeRF node did not answer."""
        with self.lock:
            self.scenes.pop(scene_id, None)
        try:
            answer = self.call(self.pin_client, PinScene.Request(scene_id=scene_id, pinned=False), 10.0, "pin_scene")
        except TeachingRefused as exc:
            return f" (not unpinned: {exc})"
        return "" if answer.success else f" (not unpinned: {answer.message})"

    # -- recording -----------------------------------------------------------------------------
    def dataset_dir(self, dataset: str):
        if problem := dataset_problem(dataset):
            raise TeachingRefused(problem)
        try:
            return confined_path(f"demos/{dataset}", self.data_dir, "dataset")
        except PathRefused as exc:
            raise TeachingRefused(str(exc)) from None

    def on_record(
        self, request: RecordDemonstration.Request, response: RecordDemonstration.Response
    ) -> RecordDemonstration.Response:
        try:
            response.episode = self.record(request)
        except TeachingRefused as exc:
            response.success, response.message = False, str(exc)
            self.get_logger().warning(f"record_demonstration refused: {exc}")
            return response
        except Exception as exc:  # answer instead of leaving the caller waiting
            response.success = False
            response.message = unexpected_failure(self.get_logger(), "record_demonstration", exc)
            return response
        response.success = True
        response.message = f"{response.episode} written to {self.dataset_dir(request.dataset)}" + self.release(
            request.scene_id
        )
        self.get_logger().info(f"record_demonstration: {response.message}")
        return response

    def record(self, request: RecordDemonstration.Request) -> str:
        """The taught episode of ``request`` written; its directory name. TeachingRefused if it cannot be."""
        if problem := task_name_problem(request.task):
            raise TeachingRefused(problem)
        if request.method not in TAUGHT_METHODS:
            raise TeachingRefused(f"method must be one of {list(TAUGHT_METHODS)}, got {request.method[:40]!r}")
        if len(request.taught_by) > MAX_NAME_CHARS or not request.taught_by.strip():
            raise TeachingRefused(f"taught_by must name the operator (1..{MAX_NAME_CHARS} characters)")
        root = self.dataset_dir(request.dataset)
        with self.lock:
            scene = self.scenes.get(request.scene_id)
            known = list(self.scenes)
        if scene is None:
            raise TeachingRefused(
                f"{request.scene_id!r} is not a scene being taught (prepare one with /mira/teach_scene); "
                f"being taught: {known}"
            )
        try:
            T_pick, T_place = transform_from_msg(request.pick_pose), transform_from_msg(request.place_pose)
        except ValueError as exc:
            raise TeachingRefused(f"bad pose: {exc}") from None
        # The negatives are drawn at random, from a seed kept in the episode.
        negatives_seed = secrets.randbits(32)
        try:
            planned = demonstration_views(
                T_pick, T_place, np.random.default_rng(negatives_seed), self.negatives, self.grid_k, self.projection
            )
        except LabelsOutsideViews as exc:
            raise TeachingRefused(str(exc)) from None
        except ValueError as exc:  # a tool axis that does not point down into the table
            raise TeachingRefused(f"the poses cannot be demonstrated: {exc}") from None
        t0 = time.monotonic()
        answer = self.call(
            self.render_client, render_request(request.scene_id, planned.views), self.render_timeout_s, "render_views"
        )
        if not answer.success:
            raise TeachingRefused(f"render refused: {answer.message}")
        rgb, depth = render_arrays(answer, len(planned.views))
        info = {
            **scene.info,
            "negatives_seed": negatives_seed,
            "times_s": {**scene.info["times_s"], "render_s": round(time.monotonic() - t0, 2)},
        }
        taught = {
            "by": request.taught_by.strip(),
            "at": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "method": request.method,
            "T_base_tip_pick": T_pick.tolist(),
            "T_base_tip_place": T_place.tolist(),
        }
        episode = demonstration_episode(request.task, planned, rgb, depth, info, scene.capture, taught=taught)
        return write_episode(root, episode).name

    def on_abandon(self, request: AbandonScene.Request, response: AbandonScene.Response) -> AbandonScene.Response:
        with self.lock:
            known = list(self.scenes)
        if request.scene_id not in known:
            response.success = False
            response.message = f"{request.scene_id!r} is not a scene being taught; being taught: {known}"
            return response
        response.success = True
        response.message = f"{request.scene_id} abandoned" + self.release(request.scene_id)
        self.get_logger().info(f"abandon_scene: {response.message}")
        return response

    def on_delete(
        self, request: DeleteDemonstration.Request, response: DeleteDemonstration.Response
    ) -> DeleteDemonstration.Response:
        try:
            root = self.dataset_dir(request.dataset)
            if not is_episode_name(request.episode):
                raise TeachingRefused(f"{request.episode[:MAX_NAME_CHARS]!r} is not an episode name")
            episode = root / request.episode
            if not (episode / EPISODE_FILE).is_file():
                raise TeachingRefused(f"no episode {request.episode} in dataset {request.dataset}")
            # Renamed away first: a reader never sees half an episode.
            doomed = root / f".{request.episode}.deleted-{secrets.token_hex(2)}"
            episode.rename(doomed)
            shutil.rmtree(doomed, ignore_errors=True)
        except TeachingRefused as exc:
            response.success, response.message = False, str(exc)
            return response
        except OSError as exc:
            response.success, response.message = False, f"delete failed: {exc}"
            return response
        response.success, response.message = True, f"{request.episode} deleted from {request.dataset}"
        self.get_logger().info(f"delete_demonstration: {response.message}")
        return response


def main(args: list[str] | None = None) -> None:
    run_node(TeachNode, args)


if __name__ == "__main__":
    main()
