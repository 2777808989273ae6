"""``/mira/calibrate_camera`` on the capture node: the wrist camera's intrinsics, distortion and
mount on the flange, from images of a ChArUco board lying on the table.

The arm moves the camera through ``calibration.num_images`` viewpoints over the board
(``calibration.viewpoints``), planned with the current camera model and mount guess, which may
be off by centimetres and degrees: the board is only required to be mostly in view. At each it
settles, takes the first raw frame after settling (not undistorted: the lens is what is being
measured) and the flange pose from the joints read at that frame. The solve is
``calibration.solve``; the files are written by ``calibration.files``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from rclpy.action import ActionServer

from mira_common.charuco_board import CharucoBoard, detect_board
from mira_common.cycle_failure import FailureReason
from mira_common.frames import pose_error
from mira_common.node_runner import finish_goal
from mira_common.ros_conversions import image_from_msg, intrinsics_to_camera_info, pose_to_msg
from mira_interfaces.action import CalibrateCamera
from mira_perception.calibration.files import write_calibration
from mira_perception.calibration.solve import CalibrationFailed, CalibrationView, calibrate
from mira_perception.calibration.viewpoints import calibration_viewpoints, joints_for_viewpoint
from mira_perception.capture_failed import CaptureFailed
from mira_perception.capture_path import link_heights_ok

if TYPE_CHECKING:
    from mira_perception.capture_node import CaptureNode

MIN_IMAGES, MAX_IMAGES = 3, 100  # a solve needs 3 views; 100 take about 3 minutes
# A board found farther than this from its configured height, or tilted more, is reported.
BOARD_HEIGHT_TOLERANCE_MM = 2.0
BOARD_TILT_TOLERANCE_DEG = 0.5


class CalibrationServer:
    def __init__(self, node: CaptureNode) -> None:
        self.node = node
        p = node.declare_parameter
        self.board = CharucoBoard(
            squares_x=p("calibration.board.squares_x", 7).value,
            squares_y=p("calibration.board.squares_y", 5).value,
            square_m=p("calibration.board.square_m", 0.04).value,
            marker_m=p("calibration.board.marker_m", 0.03).value,
            dictionary=p("calibration.board.dictionary", "DICT_5X5_100").value,
        )
        self.T_base_board_guess = self.board.face_up_pose(
            tuple(p("calibration.board_center_xyz", [0.5, 0.0, 0.003]).value),
            p("calibration.board_yaw_rad", 0.0).value,
        )
        self.num_images = p("calibration.num_images", 20).value
        directory = p("calibration.directory", "").value
        self.directory = Path(directory) if directory else node.data_dir / "calibration"
        self.server = ActionServer(
            node,
            CalibrateCamera,
            "/mira/calibrate_camera",
            execute_callback=self.execute,
            goal_callback=node.on_goal,
            cancel_callback=node.on_cancel,
            callback_group=node.group,
        )

    def execute(self, goal_handle) -> CalibrateCamera.Result:
        node, request = self.node, goal_handle.request
        result = CalibrateCamera.Result()
        count = int(request.num_images) or self.num_images
        if not MIN_IMAGES <= count <= MAX_IMAGES:
            result.message = f"calibration refused: num_images {count}: between {MIN_IMAGES} and {MAX_IMAGES}"
            result.failure_reason = FailureReason.BAD_REQUEST
            node.get_logger().warning(result.message)
            finish_goal(goal_handle, False)
            return result
        with node.busy:
            node.arm.clear_cancel()
            if node.stopping.is_set():
                node.arm.cancel()
            subs = node.open_camera()
            try:
                with node.arm.listening():
                    views, images, joints, skipped = self.collect(goal_handle, count)
                self.feedback(goal_handle, "solving", len(views), count, 0)
                intrinsics = node.camera_intrinsics()
                calibration = calibrate(views, self.board, intrinsics.width, intrinsics.height)
                self.fill(result, calibration, skipped)
                if request.write:
                    self.feedback(goal_handle, "writing", len(views), count, 0)
                    corners = [len(v.detection) for v in views]
                    written = write_calibration(self.directory, calibration, self.board, images, joints, corners)
                    result.written_files = [str(path) for path in written]
                result.success = True
                result.message = self.summary(result, calibration, count)
            except CaptureFailed as exc:
                result.success, result.message, result.failure_reason = False, str(exc), exc.reason
            except CalibrationFailed as exc:
                result.success, result.message = False, f"calibration failed: {exc}"
                result.failure_reason = FailureReason.CAPTURE_FAILED
            except OSError as exc:
                result.success = False
                result.message = f"calibrated, but writing to {self.directory} failed: {exc}"
                result.failure_reason = FailureReason.CAPTURE_FAILED
            finally:
                for sub in subs:
                    node.destroy_subscription(sub)
            if result.success:  # one call site per severity: rclpy refuses a site whose severity changes
                node.get_logger().info(f"calibration: {result.message}")
            else:
                node.get_logger().error(f"calibration: {result.message}")
            self.feedback(goal_handle, "done", result.images_used, count, 0)
            finish_goal(goal_handle, result.success)
            return result

    def feedback(self, goal_handle, stage: str, done: int, total: int, corners: int) -> None:
        goal_handle.publish_feedback(
            CalibrateCamera.Feedback(images_done=done, images_total=total, corners_seen=corners, stage=stage)
        )

    def collect(self, goal_handle, count: int):
        """Move through the viewpoints: (views with the board seen, their raw images, their joints, skipped reasons)."""
        node = self.node
        self.feedback(goal_handle, "planning", 0, count, 0)
        state = node.arm.wait_for_joint_state(2.0, newer_than_s=time.monotonic())
        if state is None:
            raise CaptureFailed("no /joint_states: is the robot driver running?", FailureReason.TOPIC_STALLED)
        node.wait_frame_after(0.0)  # the camera is on, and says what it is
        guess = node.camera_intrinsics()
        try:
            targets = calibration_viewpoints(self.board, self.T_base_board_guess, guess, count)
        except ValueError as exc:
            raise CaptureFailed(f"refused before motion: {exc}") from None
        views, images, joints, skipped = [], [], [], []
        q = state.positions
        for k, T_base_camera in enumerate(targets):
            what = f"viewpoint {k + 1} of {count}"
            q_view, reason = joints_for_viewpoint(
                node.model,
                T_base_camera,
                q,
                node.T_flange_camera,
                lambda q_: link_heights_ok(node.model, q_, node.table_z_m, node.clearance_m),
            )
            if q_view is None:
                skipped.append(f"{what}: {reason}")
                continue
            self.feedback(goal_handle, "moving", len(views), count, 0)
            settled = node.move_and_settle(
                goal_handle, q_view, what, lambda: self.feedback(goal_handle, "settling", len(views), count, 0)
            )
            q = q_view
            self.feedback(goal_handle, "imaging", len(views), count, 0)
            frame = node.wait_frame_after(settled)
            sample = node.arm.sample_near(frame.stamp_s)
            image = image_from_msg(frame.rgb_msg)
            detection = detect_board(image, self.board)
            self.feedback(goal_handle, "imaging", len(views), count, len(detection))
            if len(detection) == 0:
                skipped.append(f"{what}: the board is not in the image")
                continue
            views.append(CalibrationView(detection, node.model.fk(sample.positions)))
            images.append(image)
            joints.append(sample.positions)
        return views, images, joints, skipped

    def fill(self, result: CalibrateCamera.Result, calibration, skipped: list[str]) -> None:
        result.images_used = calibration.views_used
        result.views_skipped = skipped + calibration.views_skipped
        result.camera_info = intrinsics_to_camera_info(calibration.intrinsics, frame_id="wrist_camera_optical")
        result.flange_camera = pose_to_msg(calibration.T_flange_camera)
        result.base_board = pose_to_msg(calibration.T_base_board)
        result.intrinsics_rms_px = calibration.intrinsics_rms_px
        result.hand_eye_rms_px = calibration.hand_eye_rms_px
        result.method_spread_mm = calibration.method_spread_m * 1e3
        result.method_spread_deg = float(np.degrees(calibration.method_spread_rad))
        result.board_surface_z_m = float(calibration.T_base_board[2, 3])
        result.board_tilt_deg = float(np.degrees(np.arccos(np.clip(-calibration.T_base_board[2, 2], -1.0, 1.0))))

    def summary(self, result: CalibrateCamera.Result, calibration, count: int) -> str:
        moved_mm, turned_rad = pose_error(calibration.T_flange_camera, self.node.T_flange_camera)
        written = f"; written to {self.directory}" if result.written_files else " (not written)"
        # The table plane check: the board lies flat on the table, at the height configured for it.
        height_mm = (result.board_surface_z_m - self.T_base_board_guess[2, 3]) * 1e3
        plane = f"the board's surface {height_mm:+.1f} mm from its configured height, tilted {result.board_tilt_deg:.2f} deg"
        if abs(height_mm) > BOARD_HEIGHT_TOLERANCE_MM or result.board_tilt_deg > BOARD_TILT_TOLERANCE_DEG:
            plane += " (CHECK the table height, the board's flatness and the kinematics)"
        return (
            f"{result.images_used} of {count} images; reprojection {result.hand_eye_rms_px:.2f} px "
            f"(intrinsics alone {result.intrinsics_rms_px:.2f} px), hand-eye methods within "
            f"{result.method_spread_mm:.2f} mm / {result.method_spread_deg:.3f} deg; the mount is "
            f"{moved_mm * 1e3:.1f} mm / {np.degrees(turned_rad):.2f} deg from the configured one; {plane}{written}"
        )
