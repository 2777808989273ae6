"""Protective stops in the sim cell: a collision above the force limit, or one injected mid-cycle,
holds the arm and pauses the program as a UR controller does; the cycle ends with the reason and
what to do, the vacuum made safe; ``/mira/recover_robot`` unlocks it through the dashboard's
services and the cell runs again."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from graph_client import TopicRecorder, call, start_graph
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeSpec
from mira_common.action_call import run_action
from mira_common.arm_client import ArmClient
from mira_common.cell_geometry import DEFAULT_T_FLANGE_TIP
from mira_common.cycle_failure import FailureReason
from mira_common.frames import make_transform, rotation_x
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model
from mira_interfaces.action import Capture, Kit
from mira_interfaces.srv import InjectFault, ResetTask

pytestmark = pytest.mark.graph
FORCE_LIMIT_N = 150.0  # UR's default


@pytest.fixture(scope="module")
def cell(client_node):
    params = [config_file("cell.yaml")]
    executor = {"pose_source": "oracle", "fit_time_budget_s": 6.0}
    group = start_graph(
        [
            NodeSpec(
                "mira_sim_bridge",
                "sim_bridge",
                "sim_bridge",
                parameter_files=params,
                parameters={"protective_stop_force_n": FORCE_LIMIT_N},
            ),
            NodeSpec("mira_perception", "capture_node", "capture_node", parameter_files=params),
            NodeSpec("mira_perception", "nerf_node", "nerf_node", parameter_files=params),
            NodeSpec("mira_executor", "executor_node", "executor_node", parameter_files=params, parameters=executor),
        ]
    )
    yield group
    group.stop()


def recover(node) -> Trigger.Response:
    return call(node, Trigger, "/mira/recover_robot", Trigger.Request(), 30.0)


def test_pushing_the_cup_into_the_table_protective_stops_and_recovery_brings_it_back(client_node, cell):
    request = ResetTask.Request(task="block-insertion", seed=1, distribution="in-distribution")
    assert call(client_node, ResetTask, "/mira_sim/reset_task", request, 30.0).success
    model = UR5Model()
    arm = ArmClient(client_node, model)
    assert arm.wait_for_joint_state(10.0) is not None
    nothing = recover(client_node)
    assert nothing.success and "nothing to recover" in nothing.message
    # The cup 3 cm into the table, away from the parts: the controller pushes until the limit trips.
    T_tip = make_transform(rotation_x(np.pi), (0.45, 0.35, -0.03))
    solution = model.solve_ik(T_tip, HOME_JOINT_POSITIONS, DEFAULT_T_FLANGE_TIP, free_roll=True)
    assert solution.success, solution.message
    result = arm.move_to(solution.q, speed_fraction=0.2)
    assert not result.success and result.program_stopped, result.message
    assert "protective stop" in result.message and "/mira/recover_robot" in result.message
    assert arm.safety.mode == "protective_stop" and arm.program.running is False
    # Held where it stopped, short of the target.
    states = TopicRecorder(client_node, JointState, "/joint_states", depth=500)
    time.sleep(1.0)
    states.close()
    positions = np.array([m.position for m in states.snapshot()])
    assert np.abs(positions - positions[0]).max() < 1e-3
    refused = arm.move_to(HOME_JOINT_POSITIONS, speed_fraction=0.3)
    assert not refused.success and refused.refused and "protective stop" in refused.message
    recovered = recover(client_node)
    assert recovered.success and "protective stop unlocked" in recovered.message, recovered.message
    assert "program started" in recovered.message
    assert arm.safety.mode == "normal" and arm.program.running is True
    back = arm.move_to(HOME_JOINT_POSITIONS, speed_fraction=0.3)
    assert back.success, back.message


def test_a_protective_stop_mid_cycle_ends_it_safely_until_recovered(client_node, cell):
    request = ResetTask.Request(task="block-insertion", seed=2, distribution="in-distribution")
    assert call(client_node, ResetTask, "/mira_sim/reset_task", request, 30.0).success
    executing = threading.Event()
    injected = []

    def inject_once_executing() -> None:  # not in the feedback callback: that would hold the client's executor
        if executing.wait(300.0):
            time.sleep(1.5)  # into the primitive's moves
            fault = InjectFault.Request(fault="protective_stop", duration_s=1.0)
            injected.append(call(client_node, InjectFault, "/mira_sim/inject_fault", fault, 10.0).success)

    def on_feedback(feedback, handle) -> None:
        if feedback.stage == "executing":
            executing.set()

    injector = threading.Thread(target=inject_once_executing, daemon=True)
    injector.start()
    grasped = TopicRecorder(client_node, Bool, "/mira/suction/grasped", depth=50)
    outcome = run_action(client_node, Kit, "/mira/kit", Kit.Goal(), 600.0, on_feedback)
    injector.join(15.0)
    result = outcome.result
    assert injected == [True], "the cycle never reached its execution"
    assert not result.success and result.failure_reason == FailureReason.ROBOT_NOT_READY, result.message
    assert "protective stop" in result.message
    time.sleep(0.3)
    held = grasped.snapshot()[-1].data
    grasped.close()
    # Safe: a part hanging from the cup stays held (releasing drops it), else the vacuum is off.
    assert held == ("part still held, suction left on" in result.message), (held, result.message)
    capture = run_action(client_node, Capture, "/mira/capture", Capture.Goal(num_views=3), 60.0).result
    assert not capture.success and capture.failure_reason == FailureReason.ROBOT_NOT_READY
    assert "protective stop" in capture.message
    recovered = recover(client_node)
    assert recovered.success, recovered.message
    capture = run_action(client_node, Capture, "/mira/capture", Capture.Goal(num_views=3), 60.0).result
    assert capture.success, capture.message
