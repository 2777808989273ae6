"""Capture node and sim bridge as separate processes; the /mira/capture action called from this one."""

from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from graph_client import TopicRecorder, call, start_graph
from sensor_msgs.msg import JointState

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeSpec
from mira_common.action_call import run_action
from mira_common.capture_set import CaptureSet
from mira_common.frames import pose_error
from mira_common.ros_conversions import capture_set_from_msg, time_from_msg, transform_from_msg
from mira_interfaces.action import Capture
from mira_interfaces.srv import ResetTask

pytestmark = pytest.mark.graph


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cell-data")


@pytest.fixture(scope="module")
def cell(client_node, data_dir):
    params = [config_file("cell.yaml")]
    specs = [
        NodeSpec("mira_sim_bridge", "sim_bridge", "sim_bridge", parameter_files=params),
        NodeSpec(
            "mira_perception",
            "capture_node",
            "capture_node",
            parameter_files=params,
            parameters={"data_dir": str(data_dir)},
        ),
        # A second capture node wired to a camera topic nobody publishes: a camera that went silent.
        NodeSpec(
            "mira_perception",
            "capture_node",
            "capture_silent",
            parameter_files=params,
            parameters={
                "image_topic": "/wrist_camera/silent",
                "action_name": "/mira/capture_silent",
                "path.num_views": 3,
            },
            arguments=["--ros-args", "-r", "__node:=capture_silent"],
        ),
    ]
    group = start_graph(specs)
    yield group
    group.stop()


def run_goal(node, goal: Capture.Goal, action: str = "/mira/capture", timeout_s: float = 180.0, on_feedback=None):
    outcome = run_action(node, Capture, action, goal, timeout_s, on_feedback)
    assert outcome.accepted
    return outcome.result, outcome.feedback


def test_default_capture_records_30_views_at_their_true_poses(client_node, cell, data_dir):
    assert call(
        client_node,
        ResetTask,
        "/mira_sim/reset_task",
        ResetTask.Request(task="block-insertion", seed=3, distribution="in-distribution"),
        30.0,
    ).success
    truth = TopicRecorder(client_node, PoseStamped, "/mira_sim/true_camera_pose", depth=1000)
    result, feedback = run_goal(client_node, Capture.Goal(save_dir=str(data_dir / "capture")))
    truth.close()
    assert result.success, result.message
    capture = capture_set_from_msg(result.capture_set)
    assert len(capture) == 30
    assert {f.stage for f in feedback} >= {"planning", "moving", "settling", "imaging"}
    assert max(f.views_done for f in feedback) == 30
    truth_stamps = np.array([time_from_msg(m.header.stamp) for m in truth.snapshot()])
    errors = []
    for T, stamp in zip(capture.T_base_camera, capture.stamps_s):
        i = int(np.argmin(np.abs(truth_stamps - stamp)))
        assert abs(truth_stamps[i] - stamp) < 1e-5, "no true pose with the image's stamp"
        errors.append(pose_error(T, transform_from_msg(truth.snapshot()[i].pose)))
    pos_mm = max(e[0] for e in errors) * 1e3
    rot_deg = np.degrees(max(e[1] for e in errors))
    assert pos_mm < 1.0 and rot_deg < 0.1, f"{pos_mm:.3f} mm, {rot_deg:.3f} deg"
    # Camera centres lie on the requested circle, all distinct.
    centres = capture.T_base_camera[:, :3, 3]
    np.testing.assert_allclose(np.hypot(centres[:, 0] - 0.5, centres[:, 1]), 0.25, atol=2e-3)
    np.testing.assert_allclose(centres[:, 2], 0.4, atol=2e-3)
    saved = CaptureSet.load(data_dir / "capture")
    np.testing.assert_allclose(saved.T_base_camera, capture.T_base_camera)
    np.testing.assert_array_equal(saved.images[7], capture.images[7])
    assert result.planning_s + result.motion_s + result.image_wait_s > 0


def test_unreachable_path_is_refused_before_motion(client_node, cell, data_dir):
    joints = TopicRecorder(client_node, JointState, "/joint_states", depth=2000)
    time.sleep(0.5)
    for goal, words in ((Capture.Goal(radius_m=0.6), "beyond reach"), (Capture.Goal(height_m=0.03), "below the table")):
        result, _ = run_goal(client_node, goal)
        assert not result.success
        assert "refused before motion" in result.message and words in result.message
    # A save_dir outside the cell's data directory: refused before the arm moves, nothing written.
    for save_dir in ("../escaped", str(data_dir.parent / "elsewhere"), "/tmp"):
        result, _ = run_goal(client_node, Capture.Goal(save_dir=save_dir))
        assert not result.success and "save_dir" in result.message and "outside" in result.message, result.message
        assert result.failure_reason == "capture_failed"
    assert not (data_dir.parent / "escaped").exists() and not (data_dir.parent / "elsewhere").exists()
    joints.close()
    positions = np.array([m.position for m in joints.snapshot()])
    assert np.abs(positions - positions[0]).max() < 1e-4, "the arm moved"


def test_cancel_stops_the_arm_within_a_fraction_of_a_second(client_node, cell):
    joints = TopicRecorder(client_node, JointState, "/joint_states", depth=5000)
    cancel_time: list[float] = []

    def cancel_when_moving(fb, handle):
        if fb.stage == "moving" and fb.views_done >= 2 and not cancel_time:
            cancel_time.append(time.monotonic())
            handle.cancel_goal_async()

    result, _ = run_goal(client_node, Capture.Goal(), on_feedback=cancel_when_moving)
    joints.close()
    assert cancel_time, "never saw the arm moving"
    assert not result.success and "cancel" in result.message
    assert len(capture_set_from_msg(result.capture_set)) >= 2  # what was recorded is returned
    moving_after = [
        t for m, t in zip(joints.snapshot(), joints.times) if t > cancel_time[0] and np.abs(m.velocity).max() > 0.02
    ]
    stopped_after_s = (max(moving_after) - cancel_time[0]) if moving_after else 0.0
    assert stopped_after_s < 0.5, f"still moving {stopped_after_s:.2f} s after the cancel"


def test_silent_camera_times_out_with_an_error(client_node, cell):
    t0 = time.monotonic()
    result, _ = run_goal(client_node, Capture.Goal(), action="/mira/capture_silent", timeout_s=60.0)
    assert not result.success
    assert "/wrist_camera/silent" in result.message and "within" in result.message
    assert time.monotonic() - t0 < 30.0
    assert cell["capture_silent"].running()
