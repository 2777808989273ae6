"""Capture node: the ``/mira/capture`` action, posed wrist-camera images along a circle.

For each planned view it drives the arm over the UR driver's trajectory topic, waits until
``/joint_states`` has settled, takes the first ``/wrist_camera/image_raw`` frame stamped
after settling, and records the camera pose as forward kinematics of the joints measured at
that frame times the mount transform (not the IK target). A camera whose camera_info
carries lens distortion has its images undistorted here: capture sets hold pinhole images.
Planning lives in ``capture_path`` (no ROS); this node only moves, waits and converts. The
same node serves ``/mira/calibrate_camera`` (``calibration_server``), which moves the same
arm and camera; one of the two actions runs at a time.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image

from mira_common.arm_client import ArmClient
from mira_common.camera import CameraIntrinsics, undistort_image
from mira_common.capture_set import CaptureSet
from mira_common.captured_views import (
    CAPTURED_VIEWS_QOS,
    CAPTURED_VIEWS_TOPIC,
    CapturedView,
    capture_ended_msg,
    captured_view_to_msg,
)
from mira_common.cell_stop import on_stop_announced
from mira_common.cycle_failure import FailureReason
from mira_common.data_dir import PathRefused, cell_data_dir, confined_path
from mira_common.node_runner import FINISHED_GOAL_KEPT_S, finish_goal, run_node, wait_for_goal_to_end
from mira_common.ros_conversions import (
    capture_set_to_msg,
    image_from_msg,
    intrinsics_from_camera_info,
    time_from_msg,
    transform_from_xyz_rpy,
)
from mira_common.ur5 import UR5Model
from mira_interfaces.action import Capture
from mira_interfaces.msg import CapturedView as CapturedViewMsg
from mira_perception.calibration_server import CalibrationServer
from mira_perception.capture_failed import CaptureFailed
from mira_perception.capture_path import CirclePath, UnreachablePath, plan_capture


@dataclass
class Frame:
    rgb_msg: Image
    stamp_s: float


class CaptureNode(Node):
    def __init__(self) -> None:
        super().__init__("capture_node")
        p = self.declare_parameter
        self.default_path = CirclePath(
            center_m=tuple(p("path.center_xyz", [0.5, 0.0, 0.0]).value),
            radius_m=p("path.radius_m", 0.25).value,
            height_m=p("path.height_m", 0.4).value,
            num_views=p("path.num_views", 30).value,
        )
        self.T_flange_camera = transform_from_xyz_rpy(
            p("T_flange_camera_xyz_rpy", [0.0, -0.10, 0.0, 0.0, 0.0, 0.0]).value
        )
        self.speed_fraction = p("speed_fraction", 0.5).value
        self.settle_velocity = p("settle_velocity_rad_s", 2e-3).value
        # Still: below settle_velocity and moving less than this between two readings.
        self.settle_position_rad = p("settle_position_rad", 1e-5).value
        self.settle_timeout_s = p("settle_timeout_s", 3.0).value
        self.image_timeout_s = p("image_timeout_s", 3.0).value
        self.table_z_m = p("table_z_m", 0.0).value
        self.clearance_m = p("table_clearance_m", 0.05).value
        self.data_dir = cell_data_dir(p("data_dir", "").value)  # a goal's save_dir stays inside it
        self.image_topic = p("image_topic", "/wrist_camera/image_raw").value
        self.info_topic = p("camera_info_topic", "/wrist_camera/camera_info").value
        action_name = p("action_name", "/mira/capture").value

        # The arm's own kinematics (ur_calibration's file; "": the nominal UR5) for IK and poses.
        self.model = UR5Model.from_kinematics_file(p("kinematics_file", "").value)
        self.arm = ArmClient(self, self.model, on_demand=True)
        self.group = ReentrantCallbackGroup()
        self.busy = threading.Lock()
        self.stopping = threading.Event()  # the node is being stopped: no new work
        self.frame_cond = threading.Condition()
        self.frame: Frame | None = None
        self.camera_info: CameraInfo | None = None
        self.pinhole_intrinsics: CameraIntrinsics | None = None  # of the images of the capture in progress
        self.server = ActionServer(
            self,
            Capture,
            action_name,
            execute_callback=self.execute,
            goal_callback=self.on_goal,
            cancel_callback=self.on_cancel,
            callback_group=self.group,
            result_timeout=FINISHED_GOAL_KEPT_S,  # a result holds 30 images
        )
        self.views_pub = self.create_publisher(CapturedViewMsg, CAPTURED_VIEWS_TOPIC, CAPTURED_VIEWS_QOS)
        on_stop_announced(self, self.on_cell_stop, callback_group=self.group)
        self.calibration = CalibrationServer(self)
        self.get_logger().info(f"capture node ready: default {self.default_path}")

    # -- action plumbing -------------------------------------------------------------------
    def on_goal(self, goal: Capture.Goal) -> GoalResponse:
        if self.stopping.is_set():
            self.get_logger().warning("capture refused: the node is stopping")
            return GoalResponse.REJECT
        if self.busy.locked():
            self.get_logger().warning("capture refused: another capture is running")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def on_cell_stop(self) -> None:
        if self.busy.locked():  # a capture runs: it ends cancelled, the arm held
            self.get_logger().warning("cell stop: cancelling the capture")
            self.arm.cancel()

    def on_cancel(self, goal_handle) -> CancelResponse:
        self.get_logger().info("capture cancel requested: stopping the arm")
        self.arm.cancel()
        return CancelResponse.ACCEPT

    def stop_work(self) -> None:
        """The node is being stopped (run_node, while it still spins): a capture in flight stops
        the arm and is given a moment to end."""
        self.stopping.set()  # first: from here no goal is accepted and no capture starts moving
        if not self.busy.locked():
            return
        self.get_logger().warning("stopping mid-capture: stopping the arm")
        self.arm.cancel()
        if not wait_for_goal_to_end(self.busy):
            self.get_logger().error("the capture did not end in time after the cancel")

    def path_for(self, goal: Capture.Goal) -> CirclePath:
        d = self.default_path
        center = (goal.center.x, goal.center.y, goal.center.z) if goal.override_center else d.center_m
        return CirclePath(
            center_m=center,
            radius_m=goal.radius_m or d.radius_m,
            height_m=goal.height_m or d.height_m,
            num_views=goal.num_views or d.num_views,
        )

    def execute(self, goal_handle) -> Capture.Result:
        save_dir = None
        if goal_handle.request.save_dir:
            try:  # refused before the arm moves
                save_dir = confined_path(goal_handle.request.save_dir, self.data_dir, "save_dir")
            except PathRefused as exc:
                self.get_logger().warning(f"capture refused: {exc}")
                message = f"capture refused: {exc}"
                if goal_handle.request.stream_id:
                    self.views_pub.publish(capture_ended_msg(goal_handle.request.stream_id, 0, message))
                finish_goal(goal_handle, False)
                return Capture.Result(success=False, message=message, failure_reason=FailureReason.CAPTURE_FAILED)
        with self.busy:
            self.arm.clear_cancel()
            self.arm.take_max_state_gap_s()  # this capture's moves only
            if self.stopping.is_set():  # checked after clearing: a stop that came in between holds
                self.arm.cancel()
            result = Capture.Result()
            images, poses, joints, stamps = [], [], [], []
            times = {"planning": 0.0, "motion": 0.0, "image_wait": 0.0}
            subs = self.open_camera()
            try:
                with self.arm.listening():
                    self.run_capture(goal_handle, images, poses, joints, stamps, times)
                result.success = True
                result.message = f"captured {len(images)} views"
            except CaptureFailed as exc:
                result.success = False
                result.message = str(exc)
                result.failure_reason = exc.reason
            finally:
                for sub in subs:
                    self.destroy_subscription(sub)
            if goal_handle.request.stream_id:  # before the result: a fit that waits on it ends first
                failure = "" if result.success else result.message
                self.views_pub.publish(capture_ended_msg(goal_handle.request.stream_id, len(images), failure))
            intrinsics = self.pinhole_intrinsics
            if images and intrinsics is not None:
                capture = CaptureSet(images, np.array(poses), intrinsics, np.array(joints), np.array(stamps))
                result.capture_set = capture_set_to_msg(capture)
                if save_dir is not None:
                    try:
                        capture.save(save_dir)
                        result.message += f"; saved to {save_dir}"
                    except OSError as exc:
                        result.success = False
                        result.message += f"; saving to {save_dir} failed: {exc}"
                        result.failure_reason = FailureReason.CAPTURE_FAILED
            result.max_joint_states_gap_s = self.arm.take_max_state_gap_s()
            result.planning_s, result.motion_s, result.image_wait_s = (
                times["planning"],
                times["motion"],
                times["image_wait"],
            )
            summary = (
                f"capture: {result.message} (planning {result.planning_s:.2f} s, motion {result.motion_s:.2f} s, "
                f"image wait {result.image_wait_s:.2f} s)"
            )
            if result.success:
                self.get_logger().info(summary)
            else:
                self.get_logger().error(summary)
            finish_goal(goal_handle, result.success)
            return result

    # -- the capture itself ----------------------------------------------------------------
    def run_capture(self, goal_handle, images, poses, joints, stamps, times) -> None:
        def feedback(stage: str, done: int, total: int) -> None:
            goal_handle.publish_feedback(Capture.Feedback(views_done=done, views_total=total, stage=stage))

        t0 = time.monotonic()
        feedback("planning", 0, 0)
        state = self.arm.wait_for_joint_state(2.0, newer_than_s=time.monotonic())
        if state is None:
            raise CaptureFailed("no /joint_states: is the robot driver running?", FailureReason.TOPIC_STALLED)
        try:
            path = self.path_for(goal_handle.request)
            plan = plan_capture(
                path, self.model, self.T_flange_camera, state.positions, self.table_z_m, self.clearance_m
            )
        except (UnreachablePath, ValueError) as exc:
            raise CaptureFailed(f"refused before motion: {exc}") from None
        times["planning"] = time.monotonic() - t0
        total = len(plan.order)
        self.pinhole_intrinsics = None
        for k, q_view in enumerate(plan.joint_positions):
            feedback("moving", k, total)
            t_move = time.monotonic()
            settled = self.move_and_settle(
                goal_handle, q_view, f"view {k + 1} of {total}", lambda k=k: feedback("settling", k, total)
            )
            times["motion"] += time.monotonic() - t_move
            feedback("imaging", k, total)
            t_img = time.monotonic()
            frame = self.wait_frame_after(settled)
            times["image_wait"] += time.monotonic() - t_img
            sample = self.arm.sample_near(frame.stamp_s)
            intrinsics = self.camera_intrinsics()
            self.pinhole_intrinsics = intrinsics.pinhole()
            images.append(undistort_image(image_from_msg(frame.rgb_msg), intrinsics))
            poses.append(self.model.fk(sample.positions, self.T_flange_camera))
            joints.append(sample.positions)
            stamps.append(frame.stamp_s)
            if goal_handle.request.stream_id:
                view = CapturedView(
                    goal_handle.request.stream_id, k, total, images[-1], poses[-1], self.pinhole_intrinsics,
                    joints[-1], stamps[-1],
                )  # fmt: skip
                self.views_pub.publish(captured_view_to_msg(view))
        feedback("done", total, total)

    def move_and_settle(self, goal_handle, q: np.ndarray, what: str, on_settling) -> float:
        """Move to ``q`` and wait until still: the stamp after which a frame shows the arm at rest.
        Raises CaptureFailed (cancelled, stalled, program stopped, target not reached)."""
        motion = self.arm.move_to(q, self.speed_fraction, settle_timeout_s=self.settle_timeout_s)
        if goal_handle.is_cancel_requested or motion.cancelled:
            raise CaptureFailed(f"cancelled at {what}; the arm was stopped", FailureReason.CANCELLED)
        if not motion.success:
            reason = (
                FailureReason.TOPIC_STALLED
                if motion.states_stopped
                else FailureReason.ROBOT_NOT_READY
                if motion.program_stopped
                else FailureReason.CAPTURE_FAILED
            )
            raise CaptureFailed(f"{what}: {motion.message}", reason)
        on_settling()
        return self.wait_settled()

    def wait_settled(self) -> float:
        """Stamp of the first joint state after which the arm is still; raises on timeout."""
        deadline = time.monotonic() + self.settle_timeout_s
        last = self.arm.latest()
        while time.monotonic() < deadline:
            sample = self.arm.wait_for_joint_state(1.0, newer_than_s=last.received_s)
            if sample is None:
                raise CaptureFailed("/joint_states stopped arriving while settling", FailureReason.TOPIC_STALLED)
            if (
                np.abs(sample.velocities).max() < self.settle_velocity
                and np.abs(sample.positions - last.positions).max() < self.settle_position_rad
            ):
                return sample.stamp_s
            last = sample
        raise CaptureFailed(f"the arm did not settle within {self.settle_timeout_s:.1f} s")

    def open_camera(self) -> list:
        """Subscribe only while capturing: a simulated camera renders only for listeners."""
        with self.frame_cond:
            self.frame = None
            self.camera_info = None  # this capture's camera_info, not one from before a recalibration
        qos = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
        return [
            self.create_subscription(Image, self.image_topic, self.on_image, qos, callback_group=self.group),
            self.create_subscription(CameraInfo, self.info_topic, self.on_info, qos, callback_group=self.group),
        ]

    def on_image(self, msg: Image) -> None:
        with self.frame_cond:
            self.frame = Frame(msg, time_from_msg(msg.header.stamp))
            self.frame_cond.notify_all()

    def on_info(self, msg: CameraInfo) -> None:
        with self.frame_cond:
            self.camera_info = msg
            self.frame_cond.notify_all()

    def camera_intrinsics(self) -> CameraIntrinsics:
        """The camera as its latest camera_info describes it, lens distortion included; raises CaptureFailed."""
        with self.frame_cond:  # the first image may come a moment before the first camera_info
            if not self.frame_cond.wait_for(lambda: self.camera_info is not None, self.image_timeout_s):
                raise CaptureFailed(f"no {self.info_topic} with the images", FailureReason.TOPIC_STALLED)
            info = self.camera_info
        try:
            return intrinsics_from_camera_info(info)
        except ValueError as exc:
            raise CaptureFailed(f"{self.info_topic}: {exc}") from None

    def wait_frame_after(self, stamp_s: float) -> Frame:
        deadline = time.monotonic() + self.image_timeout_s
        with self.frame_cond:
            while self.frame is None or self.frame.stamp_s <= stamp_s:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or not self.frame_cond.wait(remaining):
                    raise CaptureFailed(
                        f"no {self.image_topic} frame stamped after settling within {self.image_timeout_s:.1f} s",
                        FailureReason.TOPIC_STALLED,
                    )
            if self.frame.rgb_msg.encoding not in ("rgb8", "bgr8"):
                raise CaptureFailed(f"{self.image_topic} has encoding {self.frame.rgb_msg.encoding}; need rgb8")
            return self.frame


def main(args: list[str] | None = None) -> None:
    run_node(CaptureNode, args, num_threads=4)


if __name__ == "__main__":
    main()
