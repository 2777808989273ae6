"""ROS 2 face of the simulated cell: the UR driver's and the wrist camera's interfaces.

To the rest of the graph this node is the real cell: ``/joint_states``, the
``scaled_joint_trajectory_controller``'s trajectory topic, ``/wrist_camera/*`` and the
``/mira/suction`` valve. Simulation-only services live under ``/mira_sim``.

Physics runs in its own thread at ``physics_hz``; simulated time advances ``speed`` times
faster than the wall clock and stamps every message (also published on ``/clock``, so
nodes run with ``use_sim_time`` when ``speed`` != 1). Starved of CPU it trails the wall clock
by at most ``max_lag_s`` and pauses the world beyond that (``mira_sim_bridge.real_time``).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Bool, Float64, String
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from mira_common.arm_client import quintic_trajectory
from mira_common.camera import CameraIntrinsics
from mira_common.camera_info_file import read_camera_info_file
from mira_common.driver_state import LATCHED, PROGRAM_RUNNING_TOPIC, SAFETY_MODE_TOPIC, SPEED_SCALING_TOPIC
from mira_common.node_runner import run_node
from mira_common.primitive_planning import PrimitivePlanner
from mira_common.request_errors import unexpected_failure
from mira_common.ros_conversions import (
    intrinsics_to_camera_info,
    joint_state_to_msg,
    pose_to_msg,
    rgb_to_msg,
    time_from_msg,
    time_to_msg,
    transform_from_msg,
    transform_from_xyz_rpy,
)
from mira_common.ur5 import UR5_JOINT_NAMES, UR5Model
from mira_common.ur_kinematics import load_ur_calibration
from mira_interfaces.srv import EvaluateTask, GetCameraPose, GetOraclePoses, InjectFault, MoveTool, ResetTask
from mira_sim_bridge.cell import SimCell, SimCellConfig
from mira_sim_bridge.layouts import reset_solvable_task
from mira_sim_bridge.real_time import RealTimePacer
from mira_sim_bridge.scripted_execution import verify_oracle
from mira_sim_bridge.tasks.block_insertion import SLOT_CLEARANCE_M
from mira_sim_bridge.trajectory import JointLimits, TrajectoryRejected, hold_plan, plan_trajectory

CAMERA_FRAME = "wrist_camera_optical"
BASE_FRAME = "base_link"
FAULTS = (
    "joint_states_silent",
    "grasp_signal_silent",
    "camera_silent",
    "suction_silent",
    "program_stopped",
    "protective_stop",  # until unlocked (/dashboard_client/unlock_protective_stop), whatever the duration
)
MAX_FAULT_S = 60.0


class SimBridge(Node):
    def __init__(self) -> None:
        super().__init__("sim_bridge")
        p = self.declare_parameter
        self.physics_hz = p("physics_hz", 240.0).value
        self.speed = p("speed", 1.0).value
        self.joint_state_hz = p("joint_state_rate_hz", 100.0).value
        self.camera_hz = p("camera_rate_hz", 5.0).value
        # The most simulated time the world may trail the wall clock before it pauses (real_time.py).
        max_lag_s = p("max_lag_s", 0.25).value
        self.intrinsics = CameraIntrinsics(
            width=p("camera.width", 640).value,
            height=p("camera.height", 480).value,
            fx=p("camera.fx", 450.0).value,
            fy=p("camera.fy", 450.0).value,
            cx=p("camera.cx", 320.0).value,
            cy=p("camera.cy", 240.0).value,
            distortion=tuple(p("camera.distortion", [0.0, 0.0, 0.0, 0.0, 0.0]).value),
        )
        # What /wrist_camera/camera_info says, as a real driver's camera_info_url: "" publishes the
        # simulated lens itself; a calibration's file publishes that calibration.
        info_url = p("camera.camera_info_url", "").value
        self.published_intrinsics = read_camera_info_file(info_url) if info_url else self.intrinsics
        self.image_noise_std = p("camera.noise_std", 0.0).value  # per pixel and channel, 0-255 scale
        self.joint_noise_std_rad = p("joint_state_noise_rad", 0.0).value  # on each reported position
        self.noise = np.random.default_rng(p("noise_seed", 0).value)
        # The pendant's speed slider: settable while running (/sim_bridge/set_parameters), as on a real cell.
        self.speed_scaling = self.checked_speed_scaling(p("speed_scaling_percent", 100.0).value) / 100.0
        self.add_on_set_parameters_callback(self.on_set_parameters)
        # A real controller protective-stops above its force limit (UR's default 150 N); 0: never.
        self.protective_stop_force_n = p("protective_stop_force_n", 0.0).value
        T_flange_camera = transform_from_xyz_rpy(
            p("camera.T_flange_camera_xyz_rpy", [0.0, -0.10, 0.0, 0.0, 0.0, 0.0]).value
        )
        # The simulated arm's own kinematics (a ur_calibration file; "": nominal), what the
        # capture node's and executor's kinematics_file must match for their poses to be true.
        kinematics_file = p("robot.kinematics_file", "").value
        kinematics = load_ur_calibration(kinematics_file) if kinematics_file else None
        initial_task = p("task.name", "").value
        initial_seed = p("task.seed", 0).value
        initial_distribution = p("task.distribution", "in-distribution").value
        slot_clearance_m = p("block_insertion.slot_clearance_m", SLOT_CLEARANCE_M).value
        if self.physics_hz <= 0 or self.speed <= 0 or self.joint_state_hz <= 0 or self.camera_hz <= 0:
            raise ValueError("physics_hz, speed, joint_state_rate_hz and camera_rate_hz must be positive")
        if self.image_noise_std < 0 or self.joint_noise_std_rad < 0:
            raise ValueError("camera.noise_std and joint_state_noise_rad must not be negative")
        self.pacer = RealTimePacer(1.0 / self.physics_hz, self.speed, max_lag_s)  # checks max_lag_s

        self.model = UR5Model()
        self.limits = JointLimits(self.model.lower_limits, self.model.upper_limits, self.model.velocity_limits)
        self.cell = SimCell(
            SimCellConfig(
                physics_hz=self.physics_hz,
                intrinsics=self.intrinsics,
                T_flange_camera=T_flange_camera,
                kinematics=kinematics,
                task_options={"block-insertion": {"slot_clearance_m": slot_clearance_m}},
            )
        )
        self.hand_planner = PrimitivePlanner(self.model, self.cell.config.T_flange_tip)
        self.lock = threading.RLock()  # guards the cell and the active plan
        # Simulated time starts at the wall clock so that, at speed 1, stamps read as wall time.
        self.sim_epoch_s = time.time()
        self.plan = hold_plan(self.cell.joint_positions(), self.sim_now())
        # The scaled trajectory controller's clock: trajectories play in it, at speed_scaling x sim time.
        self.trajectory_time_s = self.sim_now()

        services = MutuallyExclusiveCallbackGroup()
        sensors = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
        self.joint_pub = self.create_publisher(JointState, "/joint_states", sensors)
        self.clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.image_pub = self.create_publisher(Image, "/wrist_camera/image_raw", sensors)
        self.info_pub = self.create_publisher(CameraInfo, "/wrist_camera/camera_info", sensors)
        self.true_pose_pub = self.create_publisher(PoseStamped, "/mira_sim/true_camera_pose", sensors)
        self.grasped_pub = self.create_publisher(Bool, "/mira/suction/grasped", sensors)
        self.events_pub = self.create_publisher(String, "/mira_sim/events", 10)
        self.create_subscription(
            JointTrajectory, "/scaled_joint_trajectory_controller/joint_trajectory", self.on_trajectory, 10
        )
        # Its own group: a suction service made silent (a fault injected) blocks nothing else.
        self.create_service(SetBool, "/mira/suction", self.on_suction, callback_group=MutuallyExclusiveCallbackGroup())
        self.create_service(ResetTask, "/mira_sim/reset_task", self.on_reset_task, callback_group=services)
        self.create_service(EvaluateTask, "/mira_sim/evaluate", self.on_evaluate, callback_group=services)
        self.create_service(GetOraclePoses, "/mira_sim/oracle", self.on_oracle, callback_group=services)
        self.create_service(GetCameraPose, "/mira_sim/camera_pose", self.on_camera_pose, callback_group=services)
        # The hand that moves the arm in freedrive while teaching: its own group, as it waits for the arm.
        self.create_service(
            MoveTool, "/mira_sim/move_tool", self.on_move_tool, callback_group=MutuallyExclusiveCallbackGroup()
        )
        self.faults: dict[str, float] = {}  # injected fault -> monotonic time it ends
        # The UR driver's program state: latched, sent on change (mira_common.driver_state).
        self.program_pub = self.create_publisher(Bool, PROGRAM_RUNNING_TOPIC, LATCHED)
        self.program_running = True
        self.program_pub.publish(Bool(data=True))
        self.create_service(InjectFault, "/mira_sim/inject_fault", self.on_inject_fault, callback_group=services)
        self.speed_scaling_pub = self.create_publisher(Float64, SPEED_SCALING_TOPIC, sensors)
        # The controller's safety mode, as ur_io_adapter republishes the real driver's; a protective
        # stop also stops the program until it is unlocked and started again (the dashboard's services).
        self.safety_pub = self.create_publisher(String, SAFETY_MODE_TOPIC, LATCHED)
        self.safety_mode = "normal"
        self.program_paused = False
        self.safety_pub.publish(String(data=self.safety_mode))
        self.create_service(
            Trigger, "/dashboard_client/unlock_protective_stop", self.on_unlock, callback_group=services
        )
        self.create_service(Trigger, "/dashboard_client/play", self.on_play, callback_group=services)

        if initial_task:
            names = reset_solvable_task(self.cell, initial_task, initial_seed, initial_distribution)
            self.plan = hold_plan(self.cell.joint_positions(), self.sim_now())
            self.get_logger().info(f"task {initial_task} seed {initial_seed} ({initial_distribution}): {names}")
        self.running = True
        self.thread = threading.Thread(target=self.physics_loop, name="physics", daemon=True)
        self.thread.start()
        self.get_logger().info(
            f"sim cell ready: physics {self.physics_hz:.0f} Hz x{self.speed:g} real time, joint states "
            f"{self.joint_state_hz:.0f} Hz, camera {self.intrinsics.width}x{self.intrinsics.height} at {self.camera_hz:g} Hz"
        )

    # -- simulated time -------------------------------------------------------------------
    def sim_now(self) -> float:
        return self.sim_epoch_s + self.cell.time_s

    def physics_loop(self) -> None:
        pacer = self.pacer
        dt = pacer.step_s
        pacer.start(self.cell.time_s, time.monotonic())
        next_joint_state = next_camera = next_clock = next_scaling = self.cell.time_s
        reported_paused_s, next_pause_report = 0.0, time.monotonic()
        while self.running and rclpy.ok():
            wait_s, dropped_s = pacer.wait_s(self.cell.time_s, time.monotonic())
            if dropped_s > 0.0 and self.speed == 1.0:
                # At speed 1 stamps are wall time (clients use no /clock): they stay so across a pause.
                self.sim_epoch_s += dropped_s
            if pacer.paused_s - reported_paused_s > 0.0 and time.monotonic() >= next_pause_report:
                self.event(
                    f"the world paused {pacer.paused_s - reported_paused_s:.2f} s (simulated) as the "
                    f"simulator fell behind real time by over {pacer.max_lag_s:g} s ({pacer.paused_s:.1f} s in all)"
                )
                reported_paused_s, next_pause_report = pacer.paused_s, time.monotonic() + 10.0
            if wait_s > 0.0:
                time.sleep(min(0.002, wait_s))
                continue
            with self.lock:
                self.trajectory_time_s += dt * self.speed_scaling
                q_cmd, qd_cmd = self.plan.sample(self.trajectory_time_s)
                self.cell.set_joint_targets(q_cmd, qd_cmd * self.speed_scaling)
                self.cell.step()
                if self.protective_stop_force_n > 0 and self.safety_mode == "normal":
                    force_n = self.cell.robot_contact_force_n()
                    if force_n > self.protective_stop_force_n:
                        self.protective_stop(f"contact force {force_n:.0f} N over {self.protective_stop_force_n:.0f} N")
                t = self.cell.time_s
                if t >= next_joint_state:
                    next_joint_state += 1.0 / self.joint_state_hz
                    self.publish_state()
                if t >= next_clock:
                    next_clock += 0.01
                    self.clock_pub.publish(Clock(clock=time_to_msg(self.sim_now())))
                if t >= next_scaling:  # the broadcaster's state rate
                    next_scaling += 0.1
                    self.speed_scaling_pub.publish(Float64(data=100.0 * self.speed_scaling))
                if t >= next_camera:
                    next_camera = t + 1.0 / self.camera_hz
                    # Rendering costs ~0.1-0.2 s of CPU: only when someone listens (a still scene reuses its frame).
                    if self.image_pub.get_subscription_count() > 0 or self.true_pose_pub.get_subscription_count() > 0:
                        self.publish_camera()
            # Catching up (at most max_lag_s) runs step after step; yield between steps so that
            # service callbacks waiting for the lock get it (it is not fair).
            time.sleep(0)

    @staticmethod
    def checked_speed_scaling(percent: float) -> float:
        if not 0.0 <= percent <= 100.0:
            raise ValueError(f"speed_scaling_percent must be within 0..100, got {percent}")
        return float(percent)

    def on_set_parameters(self, parameters) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name != "speed_scaling_percent":
                continue
            try:
                percent = self.checked_speed_scaling(float(parameter.value))
            except (TypeError, ValueError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            with self.lock:
                self.speed_scaling = percent / 100.0
            self.event(f"speed scaling set to {percent:.0f} %")
        return SetParametersResult(successful=True)

    def faulty(self, fault: str) -> bool:
        return self.faults.get(fault, 0.0) > time.monotonic()

    def protective_stop(self, why: str) -> None:
        """Hold the arm where it is and pause the program, as a UR controller does (call with the lock)."""
        self.safety_mode = "protective_stop"
        self.program_paused = True
        self.plan = hold_plan(self.cell.joint_positions(), self.sim_now())
        self.safety_pub.publish(String(data=self.safety_mode))
        self.event(f"protective stop: {why}", error=True)

    def on_unlock(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self.lock:
            if self.safety_mode != "protective_stop":
                response.success, response.message = (
                    False,
                    f"no protective stop to unlock (safety mode {self.safety_mode})",
                )
                return response
            self.safety_mode = "normal"
            self.safety_pub.publish(String(data=self.safety_mode))
        self.event("protective stop unlocked")
        response.success, response.message = True, "Protective stop releasing"
        return response

    def on_play(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self.lock:
            if self.safety_mode != "normal":
                response.success = False
                response.message = f"cannot start the program in safety mode {self.safety_mode}: unlock it first"
                return response
            self.program_paused = False
        response.success, response.message = True, "Starting program"
        return response

    def publish_state(self) -> None:
        running = not self.faulty("program_stopped") and not self.program_paused
        if running != self.program_running:  # the controller's program stopped or started again
            self.program_running = running
            if not running:
                self.plan = hold_plan(self.cell.joint_positions(), self.sim_now())
            self.program_pub.publish(Bool(data=running))
            self.event(f"robot program {'running' if running else 'stopped'}", error=not running)
        stamp = self.sim_now()
        if not self.faulty("joint_states_silent"):
            q = self.cell.joint_positions()
            if self.joint_noise_std_rad > 0:
                q = q + self.noise.normal(0.0, self.joint_noise_std_rad, q.shape)
            self.joint_pub.publish(joint_state_to_msg(q, self.cell.joint_velocities(), stamp))
        if not self.faulty("grasp_signal_silent"):
            self.grasped_pub.publish(Bool(data=self.cell.grasped_object() is not None))

    def publish_camera(self) -> None:
        if self.faulty("camera_silent"):
            return
        stamp = self.sim_now()
        T_base_camera = self.cell.true_camera_pose()
        rgb, _ = self.cell.render_camera()
        if self.image_noise_std > 0:
            noisy = rgb + self.noise.normal(0.0, self.image_noise_std, rgb.shape)
            rgb = np.clip(np.round(noisy), 0, 255).astype(np.uint8)
        self.image_pub.publish(rgb_to_msg(rgb, stamp, CAMERA_FRAME))
        self.info_pub.publish(intrinsics_to_camera_info(self.published_intrinsics, stamp, CAMERA_FRAME))
        pose = PoseStamped(pose=pose_to_msg(T_base_camera))
        pose.header.stamp = time_to_msg(stamp)
        pose.header.frame_id = BASE_FRAME
        self.true_pose_pub.publish(pose)

    def event(self, text: str, error: bool = False) -> None:
        # rclpy fixes a log call site's severity at its first call: one site per severity.
        if error:
            self.get_logger().error(text)
        else:
            self.get_logger().info(text)
        self.events_pub.publish(String(data=text))

    # -- the UR driver's interface ----------------------------------------------------------
    def on_trajectory(self, msg: JointTrajectory) -> None:
        self.follow_trajectory(msg)

    def follow_trajectory(self, msg: JointTrajectory) -> str | None:
        """Play ``msg`` on the scaled trajectory controller; why it was not taken, or None."""
        with self.lock:
            if not self.program_running:  # as the real controller: nothing runs without its program
                self.event("trajectory ignored: the robot program is not running", error=True)
                return "the robot program is not running"
            now = self.sim_now()
            controller_now = self.trajectory_time_s
            q_now = self.cell.joint_positions()
            if len(msg.points) == 0:  # the UR controller's way to stop
                self.plan = hold_plan(q_now, now)
                self.event("trajectory: empty trajectory, stopping")
                return None
            start = time_from_msg(msg.header.stamp)  # a start in the future waits in sim time
            start = controller_now + (0.0 if start == 0.0 else max(start - now, 0.0))
            try:
                self.plan = plan_trajectory(
                    msg.joint_names,
                    [time_from_msg(pt.time_from_start) for pt in msg.points],
                    [list(pt.positions) for pt in msg.points],
                    [list(pt.velocities) for pt in msg.points],
                    UR5_JOINT_NAMES,
                    self.limits,
                    q_now,
                    start,
                )
            except TrajectoryRejected as exc:
                self.plan = hold_plan(q_now, now)
                self.event(f"trajectory rejected: {exc}; holding position", error=True)
                return f"trajectory rejected: {exc}"
            duration_s = self.plan.end_time_s - controller_now
            scaled = f" at {100 * self.speed_scaling:.0f} % speed" if self.speed_scaling < 1.0 else ""
            self.event(f"trajectory accepted: {len(msg.points)} points, {duration_s:.2f} s{scaled}")
            return None

    def on_suction(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if self.faulty("suction_silent"):
            # A hung IO service: no answer while the fault lasts, and the request is dropped (a valve
            # switching long after its caller gave up would be a fault of its own).
            time.sleep(max(0.0, self.faults["suction_silent"] - time.monotonic()))
            response.success, response.message = False, "not answered in time (injected fault); nothing switched"
            self.event(f"suction {'on' if request.data else 'off'} dropped: injected fault", error=True)
            return response
        with self.lock:
            response.message = self.cell.set_suction(bool(request.data))
        response.success = True
        self.event(f"suction {'on' if request.data else 'off'}: {response.message}")
        return response

    # -- simulation-only services -----------------------------------------------------------
    def on_inject_fault(self, request: InjectFault.Request, response: InjectFault.Response) -> InjectFault.Response:
        if request.fault not in FAULTS:
            response.success, response.message = False, f"fault must be one of {list(FAULTS)}, got {request.fault!r}"
        elif not (0.0 < request.duration_s <= MAX_FAULT_S):
            response.success = False
            response.message = f"duration_s must be in (0, {MAX_FAULT_S:g}] s, got {request.duration_s}"
        elif request.fault == "protective_stop":
            with self.lock:
                self.protective_stop("injected fault")
            response.success, response.message = True, "protective stop, until unlocked"
        else:
            self.faults[request.fault] = time.monotonic() + request.duration_s
            response.success, response.message = True, f"{request.fault} for {request.duration_s:g} s"
            self.event(f"fault injected: {response.message}", error=True)
        return response

    def on_reset_task(self, request: ResetTask.Request, response: ResetTask.Response) -> ResetTask.Response:
        try:
            with self.lock:
                names = reset_solvable_task(self.cell, request.task, int(request.seed), request.distribution)
                self.plan = hold_plan(self.cell.joint_positions(), self.sim_now())
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            self.event(f"reset_task refused: {exc}", error=True)
            return response
        response.success = True
        response.object_names = list(names)
        response.message = f"{request.task} seed {request.seed} ({request.distribution}): {len(names)} objects"
        self.event(f"reset_task: {response.message}")
        return response

    def on_evaluate(self, request: EvaluateTask.Request, response: EvaluateTask.Response) -> EvaluateTask.Response:
        try:
            with self.lock:
                result = self.cell.evaluate()
        except (ValueError, RuntimeError) as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success = True
        response.task_succeeded = bool(result.success)
        response.position_error_m = float(result.position_error_m)
        response.rotation_error_rad = float(result.rotation_error_rad)
        response.position_tolerance_m = float(result.position_tolerance_m)
        response.rotation_tolerance_rad = float(result.rotation_tolerance_rad)
        response.message = result.message
        return response

    def on_oracle(self, request: GetOraclePoses.Request, response: GetOraclePoses.Response) -> GetOraclePoses.Response:
        try:
            with self.lock:
                verified = verify_oracle(self.cell)  # planned and trial-run under the lock
        except (ValueError, RuntimeError) as exc:
            response.success, response.message = False, str(exc)
            return response
        oracle = verified.poses
        response.success = True
        response.frame_id = BASE_FRAME
        response.pick_pose = pose_to_msg(oracle.T_base_tip_pick)
        response.place_pose = pose_to_msg(oracle.T_base_tip_place)
        response.object_name = oracle.object_name
        response.message = f"pick and place {oracle.object_name}: {verified.message} ({verified.wall_time_s:.2f} s)"
        return response

    def on_camera_pose(
        self, request: GetCameraPose.Request, response: GetCameraPose.Response
    ) -> GetCameraPose.Response:
        with self.lock:
            stamp = self.sim_now()
            T = self.cell.true_camera_pose()
            q = self.cell.joint_positions()
        response.success = True
        response.camera_pose.header.stamp = time_to_msg(stamp)
        response.camera_pose.header.frame_id = BASE_FRAME
        response.camera_pose.pose = pose_to_msg(T)
        response.joint_state = joint_state_to_msg(q, stamp_s=stamp)
        return response

    def on_move_tool(self, request: MoveTool.Request, response: MoveTool.Response) -> MoveTool.Response:
        try:
            return self.move_tool(request, response)
        except Exception as exc:  # answer instead of leaving the caller waiting
            response.success, response.message = False, unexpected_failure(self.get_logger(), "move_tool", exc)
            return response

    def move_tool(self, request: MoveTool.Request, response: MoveTool.Response) -> MoveTool.Response:
        duration_s = request.duration_s or 3.0
        try:
            T_base_tip = transform_from_msg(request.tip_pose)
            if not 0.2 <= duration_s <= 60.0:
                raise ValueError(f"duration_s must be within 0.2..60 s, got {duration_s}")
        except ValueError as exc:
            response.success, response.message = False, f"move_tool refused: {exc}"
            return response
        with self.lock:
            q_now = self.cell.joint_positions()
        # A hand keeps the arm in its working posture (elbow up, upper arm above the shoulder, every
        # link over the table) and moves it the shortest way there: the executor's own IK choice.
        q_goal, problem = self.hand_planner.solve_joint_goal(T_base_tip, q_now)
        if q_goal is None:
            response.success, response.message = (
                False,
                f"move_tool refused: no arm configuration reaches it ({problem})",
            )
            return response
        if not request.duration_s:  # a hand's pace: no joint faster than about 0.6 rad/s on average
            duration_s = max(duration_s, float(np.abs(q_goal - q_now).max()) / 0.6)
        refused = self.follow_trajectory(quintic_trajectory(q_now, q_goal, duration_s, max(10, round(20 * duration_s))))
        if refused:
            response.success, response.message = False, f"move_tool: {refused}"
            return response
        with self.lock:
            end_s = self.plan.end_time_s + 0.3  # and settled
        deadline = time.monotonic() + duration_s / (self.speed * max(self.speed_scaling, 0.05)) + 10.0
        while self.trajectory_time_s < end_s and time.monotonic() < deadline:
            time.sleep(0.02)
        with self.lock:
            error_m = float(np.linalg.norm(self.cell.true_tip_pose()[:3, 3] - T_base_tip[:3, 3]))
        response.success = self.trajectory_time_s >= end_s
        response.position_error_m = error_m
        response.message = (
            f"tip {1e3 * error_m:.1f} mm from the pose" if response.success else "the arm did not get there in time"
        )
        return response

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=2.0)
        with self.lock:
            self.cell.close()


def main(args: list[str] | None = None) -> None:
    run_node(SimBridge, args, num_threads=2)


if __name__ == "__main__":
    main()
