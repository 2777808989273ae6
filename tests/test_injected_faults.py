"""Faults of the simulated driver injected mid-motion (``/mira_sim/inject_fault``), every node its
own process: ``/joint_states`` stopping for 3.5 s mid-move, the suction service not answering,
the camera going silent mid-capture. Each ends the goal with a clear error and its reason, and
leaves the arm at rest.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from graph_client import TopicRecorder, call, start_graph
from sensor_msgs.msg import JointState

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeSpec
from mira_common.action_call import run_action
from mira_interfaces.action import Capture, ExecutePickPlace
from mira_interfaces.srv import GetOraclePoses, InjectFault, ResetTask

pytestmark = pytest.mark.graph


@pytest.fixture(scope="module")
def cell(client_node):
    params = [config_file("cell.yaml")]
    group = start_graph(
        [
            NodeSpec("mira_sim_bridge", "sim_bridge", "sim_bridge", parameter_files=params),
            NodeSpec("mira_perception", "capture_node", "capture_node", parameter_files=params),
            NodeSpec("mira_executor", "executor_node", "executor_node", parameter_files=params),
        ]
    )
    yield group
    group.stop()


def oracle_goal(node, seed: int) -> ExecutePickPlace.Goal:
    request = ResetTask.Request(task="block-insertion", seed=seed, distribution="in-distribution")
    assert call(node, ResetTask, "/mira_sim/reset_task", request, 30.0).success
    oracle = call(node, GetOraclePoses, "/mira_sim/oracle", GetOraclePoses.Request(), 30.0)
    assert oracle.success
    return ExecutePickPlace.Goal(pick_pose=oracle.pick_pose, place_pose=oracle.place_pose)


def speed(msg: JointState) -> float:
    return float(np.max(np.abs(msg.velocity))) if len(msg.velocity) else 0.0


def inject(node, fault: str, duration_s: float) -> None:
    answer = call(node, InjectFault, "/mira_sim/inject_fault", InjectFault.Request(fault=fault, duration_s=duration_s))
    assert answer.success, answer.message


def run_in_thread(node, goal) -> tuple[threading.Thread, list]:
    box: list = []
    thread = threading.Thread(
        target=lambda: box.append(run_action(node, ExecutePickPlace, "/mira/execute_pick_place", goal, 120.0)),
        daemon=True,
    )
    thread.start()
    return thread, box


def fault_mid_move(node, joints: TopicRecorder, goal, fault: str, duration_s: float) -> tuple[object, float, float]:
    """Inject ``fault`` once the primitive moves the arm: (its result, seconds from the fault to
    the answer, monotonic time of the fault)."""
    thread, box = run_in_thread(node, goal)
    assert joints.wait_for(lambda m: bool(m) and speed(m[-1]) > 0.05, 30.0), "the arm never moved"
    inject(node, fault, duration_s)
    injected_at = time.monotonic()
    thread.join(30.0)
    assert box, f"no answer within 30 s of {fault}"
    return box[0].result, time.monotonic() - injected_at, injected_at


def test_joint_states_stopping_mid_move_ends_the_primitive_and_the_arm_stays_at_rest(client_node, cell):
    goal = oracle_goal(client_node, 3)
    joints = TopicRecorder(client_node, JointState, "/joint_states", depth=200)
    try:
        result, told_s, injected_at = fault_mid_move(client_node, joints, goal, "joint_states_silent", 3.5)
        print(f"/joint_states silent mid-move: failure after {told_s:.1f} s: {result.message}")
        assert not result.success and result.failure_reason == "topic_stalled", result
        assert "/joint_states stopped arriving" in result.message and "grasp signal last arrived" in result.message
        assert told_s < 6.0
        # Safe: once states flow again, they show the arm at rest, not finishing the move.
        assert joints.wait_for(lambda m: bool(m) and time.monotonic() - injected_at > 4.0, 10.0)
        time.sleep(0.5)
        assert speed(joints.snapshot()[-1]) < 1e-3, "the arm moves after the stall"
    finally:
        joints.close()


def test_a_suction_service_that_does_not_answer_ends_the_primitive_with_no_answer(client_node, cell):
    goal = oracle_goal(client_node, 5)
    inject(client_node, "suction_silent", 12.0)
    injected_at = time.monotonic()
    joints = TopicRecorder(client_node, JointState, "/joint_states", depth=200)
    try:
        outcome = run_action(client_node, ExecutePickPlace, "/mira/execute_pick_place", goal, 120.0)
        told_s = time.monotonic() - injected_at
        result = outcome.result
        print(f"suction silent: failure after {told_s:.1f} s: {result.message}")
        assert not result.success and result.failure_reason == "no_answer", result
        assert "/mira/suction" in result.message, result.message
        time.sleep(0.5)
        assert speed(joints.snapshot()[-1]) < 1e-3, "the arm moves after the failure"
    finally:
        joints.close()
    time.sleep(max(0.0, injected_at + 12.5 - time.monotonic()))  # the fault over before the next test


def test_the_camera_going_silent_mid_capture_fails_the_capture_and_stops_the_arm(client_node, cell):
    injected: list[float] = []

    def silence_when_moving(feedback, _handle) -> None:
        # Not from this callback itself: the answer to the call would wait behind it.
        if feedback.views_done >= 3 and not injected:
            injected.append(time.monotonic())
            threading.Thread(target=inject, args=(client_node, "camera_silent", 8.0), daemon=True).start()

    joints = TopicRecorder(client_node, JointState, "/joint_states", depth=200)
    try:
        outcome = run_action(client_node, Capture, "/mira/capture", Capture.Goal(), 120.0, silence_when_moving)
        assert injected, "the capture never got to its third view"
        told_s = time.monotonic() - injected[0]
        result = outcome.result
        print(f"camera silent mid-capture: failure after {told_s:.1f} s: {result.message}")
        assert not result.success and result.failure_reason == "topic_stalled", result
        assert "/wrist_camera/image_raw" in result.message, result.message
        assert told_s < 8.0
        time.sleep(0.5)
        assert speed(joints.snapshot()[-1]) < 1e-3, "the arm moves after the failure"
    finally:
        joints.close()
    time.sleep(max(0.0, injected[0] + 8.5 - time.monotonic()) if injected else 0.0)


def test_with_the_robot_program_stopped_nothing_moves_and_the_error_says_what_to_do(client_node, cell):
    goal = oracle_goal(client_node, 7)
    inject(client_node, "program_stopped", 6.0)
    injected_at = time.monotonic()
    joints = TopicRecorder(client_node, JointState, "/joint_states", depth=500)
    try:
        time.sleep(0.3)
        outcome = run_action(client_node, ExecutePickPlace, "/mira/execute_pick_place", goal, 60.0)
        result = outcome.result
        print(f"program stopped: {result.message}")
        assert not result.success and result.failure_reason == "robot_not_ready", result
        assert "robot program is not running" in result.message and "teach pendant" in result.message
        positions = np.array([m.position for m in joints.snapshot()])
        assert len(positions) > 10 and np.abs(positions - positions[0]).max() < 1e-4, "the arm moved"
    finally:
        joints.close()
    time.sleep(max(0.0, injected_at + 6.5 - time.monotonic()))


def test_the_robot_program_stopping_mid_move_ends_the_primitive_at_once(client_node, cell):
    goal = oracle_goal(client_node, 9)
    joints = TopicRecorder(client_node, JointState, "/joint_states", depth=200)
    try:
        result, told_s, injected_at = fault_mid_move(client_node, joints, goal, "program_stopped", 4.0)
        print(f"program stopped mid-move: failure after {told_s:.1f} s: {result.message}")
        assert not result.success and result.failure_reason == "robot_not_ready", result
        assert told_s < 2.0
        time.sleep(0.5)
        assert speed(joints.snapshot()[-1]) < 1e-3, "the arm moves with the program stopped"
    finally:
        joints.close()
    time.sleep(max(0.0, injected_at + 4.5 - time.monotonic()))
