"""The speed slider turned down: the sim bridge plays trajectories at the speed scaling it
publishes, as the UR driver's scaled trajectory controller does, and the capture and a whole kit
cycle run slower instead of failing their timing checks."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from graph_client import TopicRecorder, call, start_graph
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_msgs.msg import Float64

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeSpec
from mira_common.action_call import run_action
from mira_common.arm_client import ArmClient
from mira_common.driver_state import SPEED_SCALING_TOPIC
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model
from mira_interfaces.action import Capture, Kit
from mira_interfaces.srv import EvaluateTask, ResetTask

pytestmark = pytest.mark.graph


@pytest.fixture(scope="module")
def cell(client_node):
    params = [config_file("cell.yaml")]
    executor = {"pose_source": "oracle", "fit_time_budget_s": 6.0}  # the motion is what is measured here
    group = start_graph(
        [
            NodeSpec("mira_sim_bridge", "sim_bridge", "sim_bridge", parameter_files=params),
            NodeSpec("mira_perception", "capture_node", "capture_node", parameter_files=params),
            NodeSpec("mira_perception", "nerf_node", "nerf_node", parameter_files=params),
            NodeSpec("mira_executor", "executor_node", "executor_node", parameter_files=params, parameters=executor),
        ]
    )
    yield group
    set_speed_scaling(client_node, 100.0)
    group.stop()


def set_speed_scaling(node, percent: float):
    """The pendant's speed slider, as the sim bridge's parameter."""
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=percent)
    request = SetParameters.Request(parameters=[Parameter(name="speed_scaling_percent", value=value)])
    (result,) = call(node, SetParameters, "/sim_bridge/set_parameters", request, 10.0).results
    return result


def published_scaling(node) -> float:
    recorder = TopicRecorder(node, Float64, SPEED_SCALING_TOPIC, depth=5)
    assert recorder.wait_for(lambda m: len(m) >= 2, 5.0), f"nothing on {SPEED_SCALING_TOPIC}"
    recorder.close()
    return recorder.snapshot()[-1].data


def test_the_bridge_publishes_the_scaling_and_refuses_a_bad_one(client_node, cell):
    assert published_scaling(client_node) == 100.0
    refused = set_speed_scaling(client_node, 150.0)
    assert not refused.successful and "0..100" in refused.reason
    assert set_speed_scaling(client_node, 30.0).successful
    time.sleep(0.3)
    assert published_scaling(client_node) == 30.0
    assert set_speed_scaling(client_node, 100.0).successful


def test_a_capture_at_30_percent_runs_slower_and_succeeds(client_node, cell):
    goal = Capture.Goal(num_views=6)
    full = run_action(client_node, Capture, "/mira/capture", goal, 120.0).result
    assert full.success, full.message
    assert set_speed_scaling(client_node, 30.0).successful
    try:
        slow = run_action(client_node, Capture, "/mira/capture", goal, 300.0).result
    finally:
        set_speed_scaling(client_node, 100.0)
    assert slow.success, slow.message
    # Moves take about 1 / 0.3 as long; settling and imaging do not scale.
    assert slow.motion_s > 2.0 * full.motion_s, (slow.motion_s, full.motion_s)


def test_a_move_paused_by_the_slider_resumes_when_it_comes_back(client_node, cell):
    arm = ArmClient(client_node, UR5Model())
    assert arm.wait_for_joint_state(10.0) is not None
    target = HOME_JOINT_POSITIONS + np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.3])

    def pause_then_resume() -> None:
        time.sleep(0.5)
        set_speed_scaling(client_node, 0.0)
        time.sleep(4.0)  # longer than the move and its settling time
        set_speed_scaling(client_node, 100.0)

    slider = threading.Thread(target=pause_then_resume)
    t0 = time.monotonic()
    slider.start()
    result = arm.move_to(target, speed_fraction=0.3)
    slider.join()
    elapsed = time.monotonic() - t0
    assert result.success, result.message
    assert elapsed > 4.0  # it waited through the pause instead of timing out
    np.testing.assert_allclose(arm.latest().positions, target, atol=2e-3)
    assert arm.move_to(HOME_JOINT_POSITIONS, speed_fraction=0.5).success


def test_a_kit_cycle_at_30_percent_completes(client_node, cell):
    request = ResetTask.Request(task="block-insertion", seed=3, distribution="in-distribution")
    assert call(client_node, ResetTask, "/mira_sim/reset_task", request, 30.0).success
    assert set_speed_scaling(client_node, 30.0).successful
    try:
        outcome = run_action(client_node, Kit, "/mira/kit", Kit.Goal(), 900.0)
    finally:
        set_speed_scaling(client_node, 100.0)
    result = outcome.result
    assert result.success, result.message
    evaluation = call(client_node, EvaluateTask, "/mira_sim/evaluate")
    assert evaluation.success and evaluation.task_succeeded, evaluation.message
