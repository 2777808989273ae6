"""The sim bridge as its own process, driven over DDS from this one (as the capture node and executor do)."""

from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from graph_client import TopicRecorder, call
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from mira_common.arm_client import ArmClient
from mira_common.cell_geometry import DEFAULT_T_FLANGE_CAMERA, DEFAULT_T_FLANGE_TIP
from mira_common.frames import look_at_rotation, make_transform, translation
from mira_common.node_runner import BackgroundSpinner
from mira_common.ros_conversions import (
    duration_to_msg,
    image_from_msg,
    intrinsics_from_camera_info,
    time_from_msg,
    transform_from_msg,
    ur5_positions_from_msg,
)
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5_JOINT_NAMES, UR5Model
from mira_interfaces.srv import EvaluateTask, GetCameraPose, GetOraclePoses, ResetTask
from mira_policy.sim_bridge_parameters import sim_bridge_parameters_client, slot_clearance_mm
from mira_sim_bridge.tasks.block_insertion import SLOT_CLEARANCE_M
from mira_sim_bridge.tasks.calibration_markers import MARKERS_BASE_M

pytestmark = pytest.mark.graph
MODEL = UR5Model()


@pytest.fixture(scope="module")
def arm(client_node, sim_bridge) -> ArmClient:
    arm = ArmClient(client_node, MODEL)
    assert arm.wait_for_joint_state(20.0) is not None, "no /joint_states from the bridge"
    return arm


def reset(node, task: str, seed: int = 0, distribution: str = "in-distribution"):
    response = call(
        node,
        ResetTask,
        "/mira_sim/reset_task",
        ResetTask.Request(task=task, seed=seed, distribution=distribution),
        30.0,
    )
    assert response.success, response.message
    time.sleep(0.3)  # let post-reset joint states reach us
    return response


def test_joint_states_are_published_at_50_hz_or_more(client_node, arm):
    rec = TopicRecorder(client_node, JointState, "/joint_states", depth=1000)
    assert rec.wait_for(lambda m: len(m) > 0, 10.0), "no /joint_states"
    first = len(rec.snapshot())
    time.sleep(2.0)
    rec.close()
    msgs = rec.snapshot()[first - 1 :]
    stamps = np.array([time_from_msg(m.header.stamp) for m in msgs])
    assert tuple(msgs[-1].name) == UR5_JOINT_NAMES
    rate_hz = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    assert rate_hz >= 50.0, f"{rate_hz:.1f} Hz"
    assert np.all(np.diff(stamps) > 0)


def test_an_on_demand_arm_client_listens_only_inside_its_blocks(client_node, arm):
    # The capture node and executor hold /joint_states only while they move the arm; opening
    # and closing the subscription repeatedly must not stop the node's executor.
    node = rclpy.create_node("mira_test_on_demand_arm")
    spinner = BackgroundSpinner.for_node(node, num_threads=2)

    def listening_here(expected: bool) -> bool:
        # rclpy defers a destruction until the executor's wait releases the handle
        deadline = time.monotonic() + 2.0
        while True:
            infos = client_node.get_subscriptions_info_by_topic("/joint_states")
            found = any(i.node_name == "mira_test_on_demand_arm" for i in infos)
            if found == expected or time.monotonic() > deadline:
                return found
            time.sleep(0.01)

    try:
        on_demand = ArmClient(node, MODEL, on_demand=True)
        assert not listening_here(False)
        for _ in range(5):
            with on_demand.listening():
                assert listening_here(True)
                with on_demand.listening():  # nested blocks share the subscription
                    assert listening_here(True)
                sample = on_demand.wait_for_joint_state(2.0, newer_than_s=time.monotonic())
                assert sample is not None and sample.positions.shape == (6,)
            assert not listening_here(False)
            quiet_since = time.monotonic()
            time.sleep(0.3)
            assert on_demand.latest().received_s < quiet_since  # nothing arrives outside a block
        assert spinner.thread.is_alive()
    finally:
        spinner.stop()
        node.destroy_node()


def test_trajectory_is_followed_and_joint_states_reach_it(client_node, arm):
    reset(client_node, "calibration-markers")
    target = HOME_JOINT_POSITIONS + np.array([0.3, -0.2, 0.25, 0.1, -0.3, 0.5])
    result = arm.move_to(target, speed_fraction=0.5)
    assert result.success, result.message
    np.testing.assert_allclose(arm.latest().positions, target, atol=2e-3)


def test_camera_image_matches_declared_intrinsics_and_true_pose(client_node, arm):
    reset(client_node, "calibration-markers")
    eye, center = np.array([0.52, 0.02, 0.42]), np.array([0.52, -0.02, 0.0])
    sol = MODEL.solve_ik(
        make_transform(look_at_rotation(eye, center), eye),
        HOME_JOINT_POSITIONS,
        DEFAULT_T_FLANGE_CAMERA,
        free_roll=True,
    )
    assert sol.success, sol.message
    assert arm.move_to(sol.q).success
    images = TopicRecorder(client_node, Image, "/wrist_camera/image_raw", depth=5)
    infos = TopicRecorder(client_node, CameraInfo, "/wrist_camera/camera_info", depth=5)
    poses = TopicRecorder(client_node, PoseStamped, "/mira_sim/true_camera_pose", depth=20)

    def image_and_its_pose() -> tuple | None:
        """The latest image (after the first) whose true pose has arrived too: under load the
        pose of the newest image can come after it."""
        for image in reversed(images.snapshot()[1:]):
            stamp = time_from_msg(image.header.stamp)
            for pose in poses.snapshot():
                if abs(time_from_msg(pose.header.stamp) - stamp) < 1e-6:
                    return image, pose
        return None

    assert images.wait_for(lambda _: image_and_its_pose() is not None, 15.0), "no image with its true pose"
    assert infos.wait_for(lambda m: len(m) >= 1, 5.0), "no camera info"
    image_msg, pose_msg = image_and_its_pose()
    for r in (images, infos, poses):
        r.close()
    assert image_msg.encoding == "rgb8" and (image_msg.width, image_msg.height) == (640, 480)
    k = intrinsics_from_camera_info(infos.snapshot()[-1])
    assert (k.width, k.height, k.fx, k.fy, k.cx, k.cy) == (640, 480, 450.0, 450.0, 320.0, 240.0)
    T_base_camera = transform_from_msg(pose_msg.pose)
    # The bridge's true pose agrees with Pinocchio FK of the measured joints and the mount.
    q = arm.latest().positions
    np.testing.assert_allclose(T_base_camera, MODEL.fk(q, DEFAULT_T_FLANGE_CAMERA), atol=1e-3)
    rgb = image_from_msg(image_msg).astype(float)
    for name, (position, rgba) in MARKERS_BASE_M.items():
        p_cam = np.linalg.inv(T_base_camera) @ np.append(position, 1.0)
        u, v = k.project(p_cam[:3])[0]
        channel = int(np.argmax(rgba[:3]))
        others = [c for c in range(3) if c != channel]
        mask = (rgb[..., channel] > 100) & (rgb[..., others].max(axis=-1) < 0.4 * rgb[..., channel])
        vs, us = np.nonzero(mask)
        assert len(us) > 30, f"{name} not visible"
        assert np.hypot(us.mean() - u, vs.mean() - v) < 1.0, (
            f"{name}: blob at ({us.mean():.1f}, {vs.mean():.1f}), model says ({u:.1f}, {v:.1f})"
        )


def test_suction_grips_only_after_contact_and_holds(client_node, arm):
    reset(client_node, "block-insertion", seed=0)
    grasped = TopicRecorder(client_node, Bool, "/mira/suction/grasped", depth=10)
    oracle = call(client_node, GetOraclePoses, "/mira_sim/oracle")
    assert oracle.success, oracle.message
    T_pick = transform_from_msg(oracle.pick_pose)
    above = MODEL.solve_ik(T_pick @ translation((0, 0, -0.02)), HOME_JOINT_POSITIONS, DEFAULT_T_FLANGE_TIP)
    assert above.success and arm.move_to(above.q).success
    response = call(client_node, SetBool, "/mira/suction", SetBool.Request(data=True))
    assert response.success
    time.sleep(0.5)
    assert grasped.snapshot()[-1].data is False, "suction gripped from 2 cm away"
    path, q = [], above.q
    for d in np.linspace(-0.018, 0.01, 15):
        q = MODEL.solve_ik(T_pick @ translation((0, 0, d)), q, DEFAULT_T_FLANGE_TIP).q
        path.append(q)
    result = arm.move_along(path, 0.05, until=lambda: grasped.snapshot()[-1].data)
    assert result.success and result.stopped_early, result.message
    lift = MODEL.solve_ik(translation((0, 0, 0.10)) @ T_pick, q, DEFAULT_T_FLANGE_TIP)
    assert arm.move_to(lift.q, 0.2).success
    time.sleep(1.0)
    assert grasped.snapshot()[-1].data is True, "block dropped while lifting"
    lifted = transform_from_msg(call(client_node, GetOraclePoses, "/mira_sim/oracle").pick_pose)
    assert lifted[2, 3] - T_pick[2, 3] == pytest.approx(0.10, abs=0.01)
    assert call(client_node, SetBool, "/mira/suction", SetBool.Request(data=False)).success
    assert grasped.wait_for(lambda m: m[-1].data is False, 2.0)
    grasped.close()


def bad_trajectory(kind: str, q: np.ndarray) -> JointTrajectory:
    names = list(UR5_JOINT_NAMES)
    point = JointTrajectoryPoint(positions=[float(v) for v in q + 0.05], time_from_start=duration_to_msg(1.0))
    msg = JointTrajectory(joint_names=names, points=[point])
    if kind == "unknown joint":
        msg.joint_names = [*names[:5], "gripper_joint"]
    elif kind == "nan":
        point.positions[2] = float("nan")
    elif kind == "out of limits":
        point.positions[2] = 4.0
    elif kind == "non-increasing":
        second = JointTrajectoryPoint(positions=point.positions, time_from_start=duration_to_msg(0.5))
        msg.points.append(second)
    return msg


def test_invalid_requests_are_refused_and_the_bridge_keeps_running(client_node, arm, sim_bridge):
    reset(client_node, "calibration-markers")
    events = TopicRecorder(client_node, String, "/mira_sim/events", depth=50)
    pub = client_node.create_publisher(JointTrajectory, "/scaled_joint_trajectory_controller/joint_trajectory", 10)
    time.sleep(1.0)  # discovery
    q0 = arm.latest().positions
    expected = {
        "unknown joint": "unknown joints",
        "nan": "NaN",
        "out of limits": "outside its limits",
        "non-increasing": "strictly increasing",
    }
    for kind, reason in expected.items():
        pub.publish(bad_trajectory(kind, q0))
        assert events.wait_for(lambda m, r=reason: any("rejected" in e.data and r in e.data for e in m), 5.0), kind
    time.sleep(1.2)
    np.testing.assert_allclose(arm.latest().positions, q0, atol=1e-3)  # held still
    assert "trajectory rejected" in sim_bridge["sim_bridge"].output
    bad_task = call(
        client_node,
        ResetTask,
        "/mira_sim/reset_task",
        ResetTask.Request(task="juggling", seed=0, distribution="in-distribution"),
    )
    assert not bad_task.success and "block-insertion" in bad_task.message
    bad_dist = call(
        client_node,
        ResetTask,
        "/mira_sim/reset_task",
        ResetTask.Request(task="block-insertion", seed=0, distribution="sideways"),
    )
    assert not bad_dist.success and "out-of-distribution" in bad_dist.message
    reset(client_node, "calibration-markers")
    oracle = call(client_node, GetOraclePoses, "/mira_sim/oracle")
    assert not oracle.success and oracle.message
    assert call(client_node, EvaluateTask, "/mira_sim/evaluate").success
    pose = call(client_node, GetCameraPose, "/mira_sim/camera_pose")
    assert pose.success
    np.testing.assert_allclose(
        transform_from_msg(pose.camera_pose.pose),
        MODEL.fk(ur5_positions_from_msg(pose.joint_state), DEFAULT_T_FLANGE_CAMERA),
        atol=1e-3,
    )
    assert sim_bridge["sim_bridge"].running()
    assert arm.wait_for_joint_state(1.0, newer_than_s=time.monotonic()) is not None
    events.close()
    client_node.destroy_publisher(pub)


def test_the_slot_clearance_is_a_parameter_an_evaluation_can_read(client_node, sim_bridge):
    """bench/evaluate.py and collect_demos record the running bridge's slot (cell.yaml's, the task's default)."""
    assert slot_clearance_mm(sim_bridge_parameters_client(client_node)) == pytest.approx(SLOT_CLEARANCE_M * 1e3)
