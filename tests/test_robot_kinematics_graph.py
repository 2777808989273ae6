"""The arm's own kinematics in the sim cell: a bridge whose UR5 differs from the nominal one by
millimetres (as a real arm's factory calibration says), and two capture nodes, one on the nominal
model and one on the arm's ur_calibration file. Only the second records the true camera poses."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from graph_client import TopicRecorder, start_graph

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeSpec
from mira_common.action_call import run_action
from mira_common.frames import pose_error
from mira_common.ros_conversions import capture_set_from_msg, time_from_msg, transform_from_msg
from mira_common.ur_kinematics import write_ur_calibration
from mira_interfaces.action import Capture
from mira_sim_bridge.robot_description import OFFSET_ARM_KINEMATICS

pytestmark = pytest.mark.graph


@pytest.fixture(scope="module")
def kinematics_file(tmp_path_factory):
    return write_ur_calibration(tmp_path_factory.mktemp("arm") / "ur5_calibration.yaml", OFFSET_ARM_KINEMATICS)


@pytest.fixture(scope="module")
def cell(client_node, kinematics_file):
    params = [config_file("cell.yaml")]
    group = start_graph(
        [
            NodeSpec(
                "mira_sim_bridge",
                "sim_bridge",
                "sim_bridge",
                parameter_files=params,
                parameters={"robot.kinematics_file": str(kinematics_file), "task.name": "calibration-markers"},
            ),
            NodeSpec(
                "mira_perception",
                "capture_node",
                "capture_node",
                parameter_files=params,
                parameters={"kinematics_file": str(kinematics_file)},
            ),
            NodeSpec(
                "mira_perception",
                "capture_node",
                "capture_nominal",
                parameter_files=params,
                parameters={"action_name": "/mira/capture_nominal"},
                arguments=["--ros-args", "-r", "__node:=capture_nominal"],
            ),
        ]
    )
    yield group
    group.stop()


def capture_pose_errors(node, action: str) -> list[tuple[float, float]]:
    truth = TopicRecorder(node, PoseStamped, "/mira_sim/true_camera_pose", depth=1000)
    outcome = run_action(node, Capture, action, Capture.Goal(num_views=6), 120.0)
    truth.close()
    assert outcome.accepted and outcome.result.success, outcome.result.message
    capture = capture_set_from_msg(outcome.result.capture_set)
    stamps = np.array([time_from_msg(m.header.stamp) for m in truth.messages])
    return [
        pose_error(T, transform_from_msg(truth.messages[int(np.argmin(np.abs(stamps - stamp)))].pose))
        for T, stamp in zip(capture.T_base_camera, capture.stamps_s)
    ]


def test_only_the_arms_own_kinematics_gives_the_true_camera_poses(client_node, cell):
    calibrated = capture_pose_errors(client_node, "/mira/capture")
    nominal = capture_pose_errors(client_node, "/mira/capture_nominal")
    print(
        "calibrated: max", max(e[0] for e in calibrated) * 1e3, "mm", np.degrees(max(e[1] for e in calibrated)), "deg"
    )
    print("nominal: max", max(e[0] for e in nominal) * 1e3, "mm", np.degrees(max(e[1] for e in nominal)), "deg")
    assert max(e[0] for e in calibrated) < 1e-3 and np.degrees(max(e[1] for e in calibrated)) < 0.1
    assert min(e[0] for e in nominal) > 2e-3  # the nominal model puts every view millimetres off
