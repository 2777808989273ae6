"""Executor node: the ``/mira/kit`` action, one whole kitting cycle against the running graph.

capturing (``/mira/capture``) -> fitting (``/mira/fit_scene``) -> picking (``/mira/query_pick``)
-> placing (``/mira/query_place``) -> executing (the suction primitive over the UR driver's
topics and ``/mira/suction``, after the safety checks). With ``pose_source: oracle`` (sim
only) the poses come from ``/mira_sim/oracle`` instead of the policy, to test execution alone.
``/mira/tool_pose`` says where the suction tip is (FK of ``/joint_states`` with the tool offset),
which teaching by freedrive records.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
from action_msgs.msg import GoalStatus
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from std_msgs.msg import Empty
from std_srvs.srv import Trigger

from mira_common.action_call import ActionServerGone, ActionServerUnavailable, run_action
from mira_common.arm_client import ArmClient
from mira_common.cell_stop import STOP_SERVICE, stop_announcer
from mira_common.cycle_failure import PLUMBING, FailureReason, parse_reason
from mira_common.fit_beside_capture import FitBesideCapture, new_stream_id
from mira_common.fit_budget import fit_budget_problems
from mira_common.freed_memory import release_freed_memory
from mira_common.node_runner import finish_goal, run_node, wait_for_goal_to_end
from mira_common.request_errors import unexpected_failure
from mira_common.ros_conversions import joint_state_to_msg, pose_to_msg, transform_from_msg, transform_from_xyz_rpy
from mira_common.served_models import ServedModelsListener, task_name_problem
from mira_common.service_call import ServiceError, ServiceUnavailable, call_service, create_client
from mira_common.suction_primitive import (
    SuctionPrimitiveConfig,
    cup_turn_deg,
    cup_turned_primitives,
    plan_suction_primitive,
)
from mira_common.ur5 import UR5Model
from mira_common.views import MAX_GRID_K
from mira_executor.primitive_runner import SuctionClient, SuctionPrimitiveRunner
from mira_executor.robot_recovery import RobotRecovery
from mira_executor.safety import SafetyConfig, check_speeds, check_waypoints, planning_config
from mira_interfaces.action import Capture, ExecutePickPlace, FitScene, Kit
from mira_interfaces.srv import GetOraclePoses, GetToolPose, LoadScene, QueryPick, QueryPlace

# How long a cycle waits for a fit whose time budget is the NeRF node's own (its guard for an
# iteration budget is ITERATION_FIT_TIME_LIMIT_S, 1800 s).
FIT_WAIT_GUARD_S = 1800.0


def named_transform(request, field: str) -> np.ndarray:
    """``request.<field>`` as a 4x4; the ValueError names the field."""
    try:
        return transform_from_msg(getattr(request, field))
    except ValueError as exc:
        raise ValueError(f"{field}: {exc}") from None


class CycleFailed(Exception):
    def __init__(self, message: str, reason: FailureReason) -> None:
        super().__init__(message)
        self.reason = reason


def service_failure_reason(exc: ServiceError) -> FailureReason:
    return FailureReason.NODE_LEFT if isinstance(exc, ServiceUnavailable) else FailureReason.NO_ANSWER


MODELS_WAIT_S = 2.0  # for the policy node's latched /mira/policy_models before a cycle


class ExecutorNode(Node):
    def __init__(self) -> None:
        super().__init__("executor_node")
        p = self.declare_parameter
        self.pose_source = p("pose_source", "policy").value
        self.fit_seconds = p("fit_time_budget_s", 0.0).value  # 0: the NeRF node's default
        self.fit_iterations = p("fit_max_iterations", 0).value  # 0: the NeRF node's default
        # The fit starts while the capture lands (from half its views) and takes the rest as they come.
        self.fit_while_capturing = p("fit_while_capturing", True).value
        self.view_grid_size = p("view_grid_size", 0).value
        self.T_flange_tip = transform_from_xyz_rpy(p("T_flange_tip_xyz_rpy", [0.0, 0.0, 0.10, 0.0, 0.0, 0.0]).value)
        self.safety = SafetyConfig.from_lists(
            p("safety.box_min_m", [0.15, -0.55, 0.0]).value,
            p("safety.box_max_m", [0.85, 0.55, 0.6]).value,
            table_z_m=p("safety.table_z_m", 0.0).value,
            tip_table_margin_m=p("safety.tip_table_margin_m", 0.003).value,
            link_table_margin_m=p("safety.link_table_margin_m", 0.03).value,
        )
        self.primitive = SuctionPrimitiveConfig(
            approach_distance_m=p("primitive.approach_distance_m", 0.10).value,
            lift_height_m=p("primitive.lift_height_m", 0.15).value,
        )
        # False: only the primitive as asked (a cup turn moves the wrist camera's housing elsewhere)
        self.cup_turns = p("primitive.cup_turns", True).value
        if self.pose_source not in ("policy", "oracle"):
            raise ValueError(f"pose_source must be 'policy' or 'oracle', got {self.pose_source!r}")
        # The arm's own kinematics (ur_calibration's file; "": the nominal UR5) for the primitive's IK.
        kinematics_file = p("kinematics_file", "").value
        model = UR5Model.from_kinematics_file(kinematics_file)
        self.arm = ArmClient(self, model, on_demand=True)
        # /mira/tool_pose's own model: Pinocchio's data is not shared with the planner's IK in another thread.
        self.tool_model = UR5Model.from_kinematics_file(kinematics_file)
        self.tool_lock = threading.Lock()
        self.served_models = ServedModelsListener(self)
        self.suction = SuctionClient(self, on_demand=True)
        speeds = {
            "transfer": p("speeds.transfer_fraction", 0.5).value,
            "linear": p("speeds.linear_fraction", 0.15).value,
            "contact": p("speeds.contact_fraction", 0.05).value,
        }
        problems = check_speeds(speeds, self.safety)
        if problems:
            raise ValueError("; ".join(problems))
        self.runner = SuctionPrimitiveRunner(
            self,
            self.arm,
            self.suction,
            self.T_flange_tip,
            transfer_speed=speeds["transfer"],
            linear_speed=speeds["linear"],
            contact_speed=speeds["contact"],
            planning=planning_config(self.safety),
        )
        self.group = ReentrantCallbackGroup()
        self.pick_client = create_client(self, QueryPick, "/mira/query_pick", callback_group=self.group)
        self.place_client = create_client(self, QueryPlace, "/mira/query_place", callback_group=self.group)
        self.oracle_client = create_client(self, GetOraclePoses, "/mira_sim/oracle", callback_group=self.group)
        self.load_client = create_client(self, LoadScene, "/mira/load_scene", callback_group=self.group)
        self.busy = threading.Lock()
        self.cancelled = threading.Event()
        self.sub_goals: list = []  # the capture/fit goal handles in flight, to cancel them with the cycle
        self.sub_goals_lock = threading.Lock()
        self.stopping = threading.Event()  # the node is being stopped: no new work
        ActionServer(
            self,
            Kit,
            "/mira/kit",
            execute_callback=self.execute,
            goal_callback=self.on_goal,
            cancel_callback=self.on_cancel,
            callback_group=self.group,
        )
        ActionServer(
            self,
            ExecutePickPlace,
            "/mira/execute_pick_place",
            execute_callback=self.execute_given_poses,
            goal_callback=self.on_goal,
            cancel_callback=self.on_cancel,
            callback_group=self.group,
        )
        self.stop_announcer = stop_announcer(self)
        self.create_service(Trigger, STOP_SERVICE, self.on_stop, callback_group=self.group)
        self.recovery = RobotRecovery(self, self.arm, callback_group=self.group)
        self.create_service(Trigger, "/mira/recover_robot", self.on_recover, callback_group=self.group)
        self.create_service(GetToolPose, "/mira/tool_pose", self.on_tool_pose, callback_group=self.group)
        self.get_logger().info(f"executor ready: poses from {self.pose_source}")

    def on_goal(self, _goal) -> GoalResponse:
        return GoalResponse.REJECT if self.busy.locked() or self.stopping.is_set() else GoalResponse.ACCEPT

    def on_cancel(self, goal_handle) -> CancelResponse:
        self.get_logger().info("kit cancel requested: stopping the robot")
        self.cancel_work()
        return CancelResponse.ACCEPT

    def on_stop(self, _request, response: Trigger.Response) -> Trigger.Response:
        """The cell's stop: whatever moves, whoever started it, stops (``mira_common.cell_stop``)."""
        running = self.busy.locked()
        self.get_logger().warning("stop requested: " + ("cancelling the cycle" if running else "no cycle running"))
        if running:
            self.cancel_work()
        else:
            self.arm.stop()
        self.stop_announcer.publish(Empty())
        response.success = True
        response.message = (
            "stopped: the cycle was cancelled and the arm holds"
            if running
            else "stopped: no cycle was running; the arm holds"
        )
        return response

    def on_recover(self, _request, response: Trigger.Response) -> Trigger.Response:
        """After a protective stop: unlock it and start the program again (``robot_recovery``)."""
        if self.busy.locked():
            response.success, response.message = False, "a cycle is running: stop it first (/mira/stop)"
            return response
        response.success, response.message = self.recovery.recover()
        if response.success:  # one call site per severity: rclpy refuses a site whose severity changes
            self.get_logger().info(f"recover: {response.message}")
        else:
            self.get_logger().warning(f"recover: {response.message}")
        return response

    def on_tool_pose(self, _request, response: GetToolPose.Response) -> GetToolPose.Response:
        """The tip's pose from a fresh joint state: what teaching by freedrive records."""
        try:
            return self.tool_pose(response)
        except Exception as exc:  # answer instead of leaving the caller waiting
            response.success, response.message = False, unexpected_failure(self.get_logger(), "tool_pose", exc)
            return response

    def tool_pose(self, response: GetToolPose.Response) -> GetToolPose.Response:
        asked_at = time.monotonic()
        with self.arm.listening():
            sample = self.arm.wait_for_joint_state(2.0, newer_than_s=asked_at)
        if sample is None:
            response.success, response.message = False, "no /joint_states within 2 s: is the robot driver running?"
            return response
        with self.tool_lock:
            T_base_tip = self.tool_model.fk(sample.positions, self.T_flange_tip)
        response.tip_pose = pose_to_msg(T_base_tip)
        response.joint_state = joint_state_to_msg(sample.positions, stamp_s=sample.stamp_s)
        response.success = True
        response.message = f"tip at {np.round(T_base_tip[:3, 3], 4).tolist()} m"
        return response

    def cancel_work(self) -> None:
        """Make the cycle in flight stop the robot and fail (thread-safe)."""
        self.cancelled.set()
        self.arm.cancel()
        self.cancel_sub_goals()

    def cancel_sub_goals(self) -> None:
        with self.sub_goals_lock:
            handles = list(self.sub_goals)
        for handle in handles:
            handle.cancel_goal_async()

    def start_work(self) -> None:
        """Called by a cycle holding ``busy``: clear the last cycle's cancel, unless the node is
        stopping (checked after clearing, so a stop that came in between is not lost)."""
        self.cancelled.clear()
        self.arm.clear_cancel()
        if self.stopping.is_set():
            self.cancel_work()

    def stop_work(self) -> None:
        """The node is being stopped (run_node, while it still spins): a cycle in flight is
        cancelled, the robot stopped, and the cycle given a moment to end."""
        self.stopping.set()  # first: from here no goal is accepted and no cycle starts work
        if not self.busy.locked():
            return
        self.get_logger().warning("stopping mid-cycle: cancelling it and stopping the robot")
        self.cancel_work()
        if not wait_for_goal_to_end(self.busy):
            self.get_logger().error("the cycle did not end in time after the cancel")

    def execute(self, goal_handle) -> Kit.Result:
        with self.busy:
            self.start_work()
            result = Kit.Result()
            t_start = time.monotonic()
            times = {"capture": 0.0, "fit": 0.0, "render": 0.0, "policy": 0.0, "motion": 0.0}
            self.arm.take_max_state_gap_s()  # this cycle's moves only
            try:
                self.cycle(goal_handle, result, times)
                result.success = True
            except CycleFailed as exc:
                result.success = False
                result.message = str(exc)
                result.failure_reason = exc.reason
            finally:
                with self.sub_goals_lock:
                    self.sub_goals.clear()
                release_freed_memory()  # the cycle's capture set (28 MB at 640x480) passed through here
            result.max_joint_states_gap_s = max(result.max_joint_states_gap_s, self.arm.take_max_state_gap_s())
            result.capture_s, result.fit_s = times["capture"], times["fit"]
            result.render_s, result.policy_s, result.motion_s = times["render"], times["policy"], times["motion"]
            result.total_s = time.monotonic() - t_start
            stages = ", ".join(f"{k} {v:.1f} s" for k, v in times.items())
            if result.success:
                self.get_logger().info(f"kit: {result.message} ({stages}; total {result.total_s:.1f} s)")
            else:
                self.get_logger().error(f"kit failed: {result.message} ({stages}; total {result.total_s:.1f} s)")
            finish_goal(goal_handle, result.success)
            return result

    def execute_given_poses(self, goal_handle) -> ExecutePickPlace.Result:
        """Operator path: run the primitive between two given poses (same checks as a kit cycle)."""
        with self.busy:
            self.start_work()
            result = ExecutePickPlace.Result()
            t0 = time.monotonic()

            def progress(stage: str, fraction: float, detail: str = "") -> None:
                goal_handle.publish_feedback(ExecutePickPlace.Feedback(waypoint=detail or stage, progress=fraction))

            try:
                T_pick, T_place = (named_transform(goal_handle.request, field) for field in ("pick_pose", "place_pose"))
                result.message = self.execute_poses(progress, T_pick, T_place)
                result.success = True
            except CycleFailed as exc:
                result.success, result.message, result.failure_reason = False, str(exc), exc.reason
                self.get_logger().error(f"execute_pick_place: {result.message}")
            except ValueError as exc:  # a malformed pose
                result.success, result.message = False, str(exc)
                result.failure_reason = FailureReason.BAD_REQUEST
                self.get_logger().error(f"execute_pick_place: {result.message}")
            result.max_joint_states_gap_s = self.arm.take_max_state_gap_s()
            result.motion_s = time.monotonic() - t0
            finish_goal(goal_handle, result.success)
            return result

    def feedback(
        self, goal_handle, stage: str, progress: float, detail: str = "", fit: FitScene.Feedback | None = None
    ) -> None:
        feedback = Kit.Feedback(stage=stage, progress=float(progress), detail=detail)
        if fit is not None:  # the fit's numbers as numbers: the console draws its PSNR curve
            feedback.fit_iteration, feedback.fit_psnr_db = fit.iteration, fit.psnr_db
        goal_handle.publish_feedback(feedback)

    def check_cancel(self, stage: str) -> None:
        if self.cancelled.is_set():
            raise CycleFailed(f"cancelled while {stage}; the robot was stopped", FailureReason.CANCELLED)

    def sub_action(
        self,
        goal_handle,
        stage: str,
        action_type,
        name: str,
        goal,
        timeout_s: float,
        progress_of,
        failed: FailureReason,
        forward_feedback=lambda: True,
    ):
        """Run a stage's action; CycleFailed with the stage's own reason (``failed``, or the one its
        result names) or a plumbing one. Its feedback becomes the cycle's while ``forward_feedback()``."""
        handles: list = []

        def forward(fb, _handle) -> None:
            if forward_feedback():
                fraction, detail = progress_of(fb)
                self.feedback(goal_handle, stage, fraction, detail, fb if isinstance(fb, FitScene.Feedback) else None)

        def accepted(handle) -> None:
            handles.append(handle)
            with self.sub_goals_lock:
                self.sub_goals.append(handle)
            if self.cancelled.is_set():  # the cycle was cancelled while the goal was on its way
                handle.cancel_goal_async()

        try:
            outcome = run_action(self, action_type, name, goal, timeout_s, forward, on_accepted=accepted)
        except (ActionServerGone, ActionServerUnavailable) as exc:
            raise CycleFailed(f"{stage}: {exc}", FailureReason.NODE_LEFT) from None
        except TimeoutError as exc:
            raise CycleFailed(f"{stage}: {exc}", FailureReason.NO_ANSWER) from None
        finally:
            with self.sub_goals_lock:
                self.sub_goals = [h for h in self.sub_goals if all(h is not mine for mine in handles)]
        self.check_cancel(stage)
        if not outcome.accepted:
            raise CycleFailed(f"{stage}: {name} refused the goal (busy?)", failed)
        if outcome.status != GoalStatus.STATUS_SUCCEEDED or not outcome.result.success:
            reason = parse_reason(getattr(outcome.result, "failure_reason", "")) or failed
            raise CycleFailed(f"{stage}: {outcome.result.message}", reason)
        return outcome.result

    def cycle(self, goal_handle, result: Kit.Result, times: dict[str, float]) -> None:
        request = goal_handle.request
        problems = fit_budget_problems(request.fit_time_budget_s, request.fit_max_iterations, prefix="fit_")
        if request.view_grid_size > MAX_GRID_K:
            problems.append(f"view_grid_size must be 0..{MAX_GRID_K}, got {request.view_grid_size}")
        if request.task and (problem := task_name_problem(request.task)):
            problems.append(problem)
        elif self.pose_source == "policy":
            # None: no policy node has said what it serves (latched: it would have come by now);
            # the pick query then fails with the reason.
            served = self.served_models.wait(MODELS_WAIT_S)
            if served is not None and (refusal := served.refusal(request.task)):
                problems.append(refusal)
        if problems:  # before anything moves
            raise CycleFailed("refused: " + "; ".join(problems), FailureReason.BAD_REQUEST)
        if request.scene_file:
            scene_id = self.load_scene(request.scene_file, result)
        else:
            scene_id = self.capture_and_fit(goal_handle, request, result, times)
        result.scene_id = scene_id
        t0 = time.monotonic()
        T_pick, T_place = self.choose_poses(
            goal_handle, scene_id, request.view_grid_size or self.view_grid_size, times, result, request.task
        )
        times["policy"] = time.monotonic() - t0
        result.pick_pose, result.place_pose = pose_to_msg(T_pick), pose_to_msg(T_place)
        self.check_cancel("choosing poses")
        if request.dry_run:
            result.message = f"dry run: pick at {np.round(T_pick[:3, 3], 3).tolist()}, place at {np.round(T_place[:3, 3], 3).tolist()}"
            return
        t0 = time.monotonic()
        message = self.execute_poses(lambda *a: self.feedback(goal_handle, *a), T_pick, T_place)
        times["motion"] = time.monotonic() - t0
        result.message = message

    def capture_and_fit(self, goal_handle, request: Kit.Goal, result: Kit.Result, times: dict[str, float]) -> str:
        """Capture the scene and fit the NeRF to it: the fitted scene's id. With
        ``fit_while_capturing`` the fit runs while the views land; ``times["fit"]`` is then the
        part of the fit after the capture, what it adds to the cycle."""
        seconds = request.fit_time_budget_s or self.fit_seconds
        iterations = request.fit_max_iterations or self.fit_iterations
        stream_id = new_stream_id(self.get_name()) if self.fit_while_capturing else ""
        capture_done = threading.Event()
        stopped_the_capture = threading.Event()

        def fit(capture_set=None) -> FitScene.Result:
            goal = FitScene.Goal(time_budget_s=seconds, max_iterations=iterations, stream_id=stream_id)
            if capture_set is not None:
                goal.capture_set = capture_set
            return self.sub_action(
                goal_handle,
                "fitting",
                FitScene,
                "/mira/fit_scene",
                goal,
                # the NeRF node's own time limit guards the fit; this only catches a node that never answers
                (seconds or FIT_WAIT_GUARD_S) + 300.0,
                lambda fb: (fb.progress, f"iteration {fb.iteration}, PSNR {fb.psnr_db:.1f} dB"),
                FailureReason.FIT_FAILED,
                forward_feedback=capture_done.is_set,
            )

        def on_fit_failure(exc: Exception) -> None:
            # The NeRF node went away mid-capture: the cycle cannot succeed, stop the capture too.
            # (A fit that failed on its own may have failed for the capture's failure: that
            # capture's own result says why.)
            if isinstance(exc, CycleFailed) and exc.reason in PLUMBING and not capture_done.is_set():
                stopped_the_capture.set()
                self.cancel_sub_goals()

        fitter = FitBesideCapture(fit, self.cancel_sub_goals, on_fit_failure).start() if stream_id else None
        t0 = time.monotonic()
        self.feedback(goal_handle, "capturing", 0.0)
        try:
            capture = self.sub_action(
                goal_handle,
                "capturing",
                Capture,
                "/mira/capture",
                Capture.Goal(stream_id=stream_id),
                600.0,
                lambda fb: (fb.views_done / max(1, fb.views_total), f"{fb.stage} {fb.views_done}/{fb.views_total}"),
                FailureReason.CAPTURE_FAILED,
            )
        except CycleFailed:
            if fitter is not None:
                fitter.abandon()
                if stopped_the_capture.is_set() and fitter.error is not None:
                    raise fitter.error from None
            raise
        result.max_joint_states_gap_s = capture.max_joint_states_gap_s
        times["capture"] = time.monotonic() - t0
        capture_done.set()
        t0 = time.monotonic()
        self.feedback(goal_handle, "fitting", 0.0)
        try:
            fit_result = fit(capture.capture_set) if fitter is None else fitter.result()
        finally:
            times["fit"] = time.monotonic() - t0
        result.fit_iterations, result.fit_psnr_db = fit_result.iterations, fit_result.final_psnr_db
        result.fit_during_capture_s = fit_result.while_capturing_s
        return fit_result.scene_id

    def load_scene(self, path: str, result: Kit.Result) -> str:
        """A saved fit loaded into the NeRF node (paired comparisons act on one fit): its scene id."""
        try:
            loaded = call_service(self.load_client, LoadScene.Request(path=path), 120.0)
        except ServiceError as exc:
            raise CycleFailed(f"loading {path}: {exc}", service_failure_reason(exc)) from None
        if not loaded.success:
            raise CycleFailed(f"loading {path}: {loaded.message}", FailureReason.FIT_FAILED)
        try:
            info = json.loads(loaded.info_json or "{}")
        except ValueError:
            info = {}
        result.fit_iterations = int(info.get("iterations", 0))
        result.fit_psnr_db = float(info.get("final_psnr_db", 0.0))
        return loaded.scene_id

    def choose_poses(
        self,
        goal_handle,
        scene_id: str,
        grid: int,
        times: dict[str, float],
        result: Kit.Result | None = None,
        task: str = "",
    ) -> tuple[np.ndarray, np.ndarray]:
        """(T_base_tip at pick, at place) from ``task``'s model ("": the policy node's default);
        ``result``, when given, gets the answers' pictures."""
        try:
            if self.pose_source == "oracle":
                self.feedback(goal_handle, "picking", 0.0, "oracle")
                oracle = call_service(self.oracle_client, GetOraclePoses.Request(), 30.0)
                if not oracle.success:
                    raise CycleFailed(f"picking: {oracle.message}", FailureReason.POLICY_REFUSED)
                self.feedback(goal_handle, "placing", 1.0, "oracle")
                return transform_from_msg(oracle.pick_pose), transform_from_msg(oracle.place_pose)
            self.feedback(goal_handle, "picking", 0.0)
            pick = call_service(
                self.pick_client, QueryPick.Request(scene_id=scene_id, view_grid_size=grid, task=task), 300.0
            )
            if not pick.success:
                raise CycleFailed(
                    f"picking: {pick.message}", parse_reason(pick.failure_reason) or FailureReason.POLICY_REFUSED
                )
            if result is not None:
                result.pick_view_index, result.pick_score = pick.view_index, pick.score
                result.pick_view_rgb, result.pick_value_map = pick.view_rgb, pick.value_map
            self.feedback(goal_handle, "placing", 0.0, f"pick score {pick.score:.3f} in view {pick.view_index}")
            place = call_service(
                self.place_client,
                QueryPlace.Request(
                    scene_id=scene_id,
                    view_grid_size=grid,
                    pick_view_index=pick.view_index,
                    pick_u=pick.u,
                    pick_v=pick.v,
                    pick_pose=pick.pick_pose,
                    task=task,
                ),
                300.0,
            )
            if not place.success:
                reason = parse_reason(place.failure_reason) or FailureReason.POLICY_REFUSED
                raise CycleFailed(f"placing: {place.message}", reason)
            if result is not None:
                result.place_view_index, result.place_score = place.view_index, place.score
                result.place_view_rgb, result.place_value_map = place.view_rgb, place.value_map
            times["render"] = pick.render_s + place.render_s
            return transform_from_msg(pick.pick_pose), transform_from_msg(place.place_pose)
        except ServiceError as exc:
            raise CycleFailed(f"choosing poses: {exc}", service_failure_reason(exc)) from None

    def execute_poses(self, progress, T_pick: np.ndarray, T_place: np.ndarray) -> str:
        """Plan, check and run the primitive; ``progress(stage, fraction, detail)``."""
        waypoints = plan_suction_primitive(T_pick, T_place, self.primitive)
        problems = check_waypoints(waypoints, self.safety)
        if problems:
            raise CycleFailed("executing: refused before motion: " + "; ".join(problems), FailureReason.SAFETY_REFUSED)
        names = [wp.name for wp in waypoints]
        # The cup-turned alternatives have the same tip positions: the safety check above holds for them.
        outcome = self.runner.run_first(
            cup_turned_primitives(T_pick, T_place, self.primitive) if self.cup_turns else [waypoints],
            progress=lambda name: progress("executing", names.index(name) / len(names), name),
        )
        self.check_cancel("executing")
        if not outcome.success:
            raise CycleFailed(
                f"executing: {outcome.message}", parse_reason(outcome.reason) or FailureReason.MOTION_BLOCKED
            )
        progress("done", 1.0)
        turn_deg = cup_turn_deg(outcome.alternative)
        turn = f"; cup turned {turn_deg:+d} deg to reach it" if turn_deg else ""
        return f"pick-and-place executed ({outcome.stage_times_s.get('total', 0.0):.1f} s of motion{turn})"


def main(args: list[str] | None = None) -> None:
    run_node(ExecutorNode, args, num_threads=6)


if __name__ == "__main__":
    main()
