"""The views of a capture as they land, on ``/mira/capture/views`` (mira_interfaces/CapturedView).

The capture node publishes each view of a goal that has a ``stream_id``, then one ending message;
the NeRF node fits while they land. Reliable and deep enough for a whole capture, so that a
subscriber that is slow for a moment (a fit step holds the GIL) loses nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy

from mira_common.camera import CameraIntrinsics
from mira_common.ros_conversions import (
    image_from_msg,
    intrinsics_from_camera_info,
    intrinsics_to_camera_info,
    joint_state_to_msg,
    pose_to_msg,
    rgb_to_msg,
    time_from_msg,
    transform_from_msg,
    ur5_positions_from_msg,
)

CAPTURED_VIEWS_TOPIC = "/mira/capture/views"
CAPTURED_VIEWS_QOS = QoSProfile(depth=128, reliability=ReliabilityPolicy.RELIABLE)


@dataclass
class CapturedView:
    stream_id: str
    index: int
    views_total: int
    image: np.ndarray  # (H, W, 3) uint8 RGB, pinhole
    T_base_camera: np.ndarray
    intrinsics: CameraIntrinsics
    joint_positions: np.ndarray
    stamp_s: float


def captured_view_to_msg(view: CapturedView):
    from mira_interfaces.msg import CapturedView as CapturedViewMsg

    msg = CapturedViewMsg(stream_id=view.stream_id, index=view.index, views_total=view.views_total)
    msg.image = rgb_to_msg(view.image, view.stamp_s, "wrist_camera_optical")
    msg.camera_pose = pose_to_msg(view.T_base_camera)
    msg.camera_info = intrinsics_to_camera_info(view.intrinsics, view.stamp_s, "wrist_camera_optical")
    msg.joint_state = joint_state_to_msg(view.joint_positions, stamp_s=view.stamp_s)
    return msg


def capture_ended_msg(stream_id: str, views_total: int, failure: str = ""):
    """The stream's last message: the capture is complete (``failure`` empty) or failed."""
    from mira_interfaces.msg import CapturedView as CapturedViewMsg

    return CapturedViewMsg(stream_id=stream_id, views_total=views_total, ended=True, failure=failure)


def captured_view_from_msg(msg) -> CapturedView:
    """Raises ValueError (readable) for a view that cannot be used."""
    return CapturedView(
        stream_id=msg.stream_id,
        index=int(msg.index),
        views_total=int(msg.views_total),
        image=image_from_msg(msg.image),
        T_base_camera=transform_from_msg(msg.camera_pose),
        intrinsics=intrinsics_from_camera_info(msg.camera_info),
        joint_positions=ur5_positions_from_msg(msg.joint_state),
        stamp_s=time_from_msg(msg.image.header.stamp),
    )
