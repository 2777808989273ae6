"""Executor node with the whole perception graph, each in its own process; poses from the sim oracle.

The learned-policy cycle is tested in test_kit_policy_graph.py; here the poses are known to be
right, so what is tested is the cycle's plumbing, the execution and its safety.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from graph_client import TopicRecorder, call, start_graph
from rclpy.context import Context
from sensor_msgs.msg import JointState

from mira_bringup.executables import config_file, resolve_executable
from mira_bringup.processes import NodeSpec
from mira_common.action_call import run_action
from mira_common.captured_views import CAPTURED_VIEWS_TOPIC
from mira_common.cycle_failure import PLUMBING
from mira_common.frames import make_transform, rotation_x
from mira_common.node_runner import BackgroundSpinner
from mira_common.ros_conversions import pose_to_msg
from mira_interfaces.action import ExecutePickPlace, Kit
from mira_interfaces.msg import CapturedView
from mira_interfaces.srv import EvaluateTask, ResetTask

pytestmark = pytest.mark.graph
DOWN = rotation_x(np.pi)  # tip z pointing down


def cell_specs(**executor_parameters):
    params = [config_file("cell.yaml")]
    executor = {"pose_source": "oracle", "fit_time_budget_s": 6.0, **executor_parameters}
    return [
        NodeSpec("mira_sim_bridge", "sim_bridge", "sim_bridge", parameter_files=params),
        NodeSpec("mira_perception", "capture_node", "capture_node", parameter_files=params),
        NodeSpec("mira_perception", "nerf_node", "nerf_node", parameter_files=params),
        NodeSpec("mira_executor", "executor_node", "executor_node", parameter_files=params, parameters=executor),
    ]


@pytest.fixture(scope="module")
def cell(client_node):
    group = start_graph(cell_specs())
    yield group
    group.stop()


def reset(node, seed: int) -> None:
    request = ResetTask.Request(task="block-insertion", seed=seed, distribution="in-distribution")
    assert call(node, ResetTask, "/mira_sim/reset_task", request, 30.0).success


def test_unsafe_or_unreachable_poses_are_refused_before_motion(client_node, cell):
    reset(client_node, 1)
    joints = TopicRecorder(client_node, JointState, "/joint_states", depth=5000)
    assert joints.wait_for(lambda m: len(m) > 10, 5.0)
    good_place = make_transform(DOWN, (0.5, 0.2, 0.1))
    cases = {
        "outside the workspace box": make_transform(DOWN, (1.2, 0.0, 0.1)),
        "below the table margin": make_transform(DOWN, (0.5, 0.0, -0.05)),
        "beyond reach": make_transform(DOWN, (0.84, 0.5, 0.3)),  # inside the box, out of the arm's reach
    }
    for reason, T_pick in cases.items():
        goal = ExecutePickPlace.Goal(pick_pose=pose_to_msg(T_pick), place_pose=pose_to_msg(good_place))
        outcome = run_action(client_node, ExecutePickPlace, "/mira/execute_pick_place", goal, 60.0)
        assert not outcome.result.success and reason in outcome.result.message, outcome.result.message
    joints.close()
    positions = np.array([m.position for m in joints.snapshot()])
    assert len(positions) > 10 and np.abs(positions - positions[0]).max() < 1e-4, "the arm moved"


def test_kit_cycle_runs_every_stage_and_solves_the_scene(client_node, cell):
    reset(client_node, 3)
    outcome = run_action(client_node, Kit, "/mira/kit", Kit.Goal(), 400.0)
    result = outcome.result
    assert result.success, result.message
    stages = [f.stage for f in outcome.feedback]
    assert [s for i, s in enumerate(stages) if i == 0 or stages[i - 1] != s][:6] == [
        "capturing",
        "fitting",
        "picking",
        "placing",
        "executing",
        "done",
    ]
    assert result.capture_s > 1.0 and result.fit_s > 1.0 and result.motion_s > 1.0
    # The fit started on the views landed while the arm moved on (fit_while_capturing, the default).
    assert 1.0 < result.fit_during_capture_s < result.capture_s, result.fit_during_capture_s
    assert result.failure_reason == "" and result.fit_iterations > 0 and result.fit_psnr_db > 10.0
    # The stream the motion waits on kept coming: a stalled executor froze it for seconds.
    assert 0.0 < result.max_joint_states_gap_s < 1.0, result.max_joint_states_gap_s
    assert result.total_s >= result.capture_s + result.fit_s + result.motion_s
    evaluation = call(client_node, EvaluateTask, "/mira_sim/evaluate")
    assert evaluation.success and evaluation.task_succeeded, evaluation.message


def test_cancelling_the_cycle_stops_the_arm(client_node, cell):
    reset(client_node, 5)
    joints = TopicRecorder(client_node, JointState, "/joint_states", depth=10000)
    cancelled_at: list[float] = []

    def cancel_while_capturing(fb, handle):
        if fb.stage == "capturing" and "moving 3/" in fb.detail and not cancelled_at:
            cancelled_at.append(time.monotonic())
            handle.cancel_goal_async()

    outcome = run_action(client_node, Kit, "/mira/kit", Kit.Goal(), 200.0, cancel_while_capturing)
    joints.close()
    assert cancelled_at, "never saw the capture moving"
    assert not outcome.result.success and "cancel" in outcome.result.message
    assert outcome.result.failure_reason == "cancelled", outcome.result.failure_reason
    moving = [
        t for m, t in zip(joints.snapshot(), joints.times) if t > cancelled_at[0] and np.abs(m.velocity).max() > 0.02
    ]
    assert not moving or max(moving) - cancelled_at[0] < 0.5


def _start_kit_once(env: dict[str, str]) -> subprocess.Popen:
    """``kit_once`` as a user runs it, against the graph of ``env``'s DDS domain (output merged)."""
    return subprocess.Popen(
        [str(resolve_executable("mira_executor", "kit_once"))],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )


def _moving(joints: TopicRecorder, since: float) -> list[float]:
    """Receive times (monotonic, from ``since``) of the joint states that show the arm moving."""
    return [t - since for m, t in zip(joints.snapshot(), joints.times) if np.abs(m.velocity).max() > 0.02]


def test_interrupting_kit_once_cancels_the_cycle(client_node, cell):
    # Ctrl-C on kit_once must stop the robot, not leave the cycle running with nobody watching.
    reset(client_node, 5)
    joints = TopicRecorder(client_node, JointState, "/joint_states", depth=10000)
    kit_once = _start_kit_once(os.environ.copy())
    try:
        started = time.monotonic()
        assert joints.wait_for(lambda _: bool(_moving(joints, started)), 60.0), "the capture never moved the arm"
        logged_before = len(cell["executor_node"].output)
        interrupted_at = time.monotonic()
        kit_once.send_signal(signal.SIGINT)
        out, _ = kit_once.communicate(timeout=15.0)
    finally:
        if kit_once.poll() is None:
            kit_once.kill()
    time.sleep(max(0.0, interrupted_at + 5.0 - time.monotonic()))
    joints.close()
    assert kit_once.returncode == 130 and "asked to cancel" in out, out
    assert "kit cancel requested" in cell["executor_node"].output[logged_before:]
    # A move already begun may end (the capture stops between poses); the cycle must not go on.
    late = [t for t in _moving(joints, interrupted_at) if t > 2.5]
    assert not late, f"the arm still moved {max(late, default=0):.1f} s after kit_once was interrupted"


@contextlib.contextmanager
def own_cell(domain_offset: int):
    """A graph of its own on a DDS domain of its own (the module's graph is still up), for a test
    that stops or kills one of its nodes: (group, env, a node to watch it from, kit_once starter)."""
    domain = int(os.environ["ROS_DOMAIN_ID"]) + domain_offset
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
    group = start_graph(cell_specs(), env)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    watcher = rclpy.create_node("arm_watcher", context=context)
    spinner = BackgroundSpinner.for_node(watcher, 2, context)
    started: list[subprocess.Popen] = []

    def start_kit_once() -> subprocess.Popen:
        started.append(_start_kit_once(env))
        return started[-1]

    try:
        yield group, watcher, start_kit_once
    finally:
        for kit_once in started:
            if kit_once.poll() is None:
                kit_once.kill()
        spinner.stop()
        watcher.destroy_node()
        rclpy.shutdown(context=context)
        group.stop()


def test_stopping_the_executor_mid_cycle_stops_the_arm():
    # SIGINT to the executor node (an operator's Ctrl-C on it, or the stack stopping) during a
    # cycle: the node stops the robot on its way out.
    with own_cell(61) as (group, watcher, start_kit_once):
        joints = TopicRecorder(watcher, JointState, "/joint_states", depth=10000)
        kit_once = start_kit_once()
        started = time.monotonic()
        assert joints.wait_for(lambda _: bool(_moving(joints, started)), 60.0), "the capture never moved the arm"
        executor = group["executor_node"]
        stopped_at = time.monotonic()
        executor.process.send_signal(signal.SIGINT)
        executor.process.wait(timeout=20.0)
        out, _ = kit_once.communicate(timeout=30.0)  # the cycle ended (cancelled), not left hanging
        time.sleep(max(0.0, stopped_at + 6.0 - time.monotonic()))
        joints.close()
        assert executor.process.returncode == 0, executor.output[-2000:]
        assert "stopping mid-cycle" in executor.output, executor.output[-2000:]
        assert kit_once.returncode == 1 and "FAILURE" in out, out
        late = [t for t in _moving(joints, stopped_at) if t > 3.0]
        assert not late, f"the arm still moved {max(late, default=0):.1f} s after the executor was stopped"


def test_killing_the_bridge_mid_cycle_ends_kit_once_with_a_clear_error():
    # A graph of its own, on a DDS domain of its own (the module's graph is still up): this test kills its robot.
    env = {**os.environ, "ROS_DOMAIN_ID": str(int(os.environ["ROS_DOMAIN_ID"]) + 60)}
    group = start_graph(cell_specs(), env)
    try:
        kit_once = _start_kit_once(env)
        time.sleep(6.0)  # well into the capture
        assert kit_once.poll() is None, kit_once.communicate()[0]
        killed_at = time.monotonic()
        group["sim_bridge"].signal_group(9)
        try:
            out, _ = kit_once.communicate(timeout=30.0)
        except subprocess.TimeoutExpired:
            kit_once.kill()
            logs = "\n".join(f"--- {n}\n{group[n].output[-3000:]}" for n in ("capture_node", "executor_node"))
            pytest.fail(f"kit_once still running 30 s after the bridge died\n{logs}")
        elapsed = time.monotonic() - killed_at
        assert kit_once.returncode == 1
        # The reason depends on where the cycle was (no joint states, target not reached, service gone).
        assert "FAILURE - capturing:" in out, out
        # Whatever the stage, a robot that went away is plumbing, never blamed on the policy.
        assert any(f"[{r}]" in out for r in PLUMBING), out
        assert elapsed < 10.0, f"took {elapsed:.1f} s to notice"
        for name in ("capture_node", "nerf_node", "executor_node"):
            assert group[name].running(), f"{name} died with the bridge"
    finally:
        group.stop()
        if "kit_once" in locals() and kit_once.poll() is None:
            kit_once.kill()


def test_killing_the_nerf_node_while_it_fits_the_capture_ends_the_cycle_and_stops_the_arm():
    # The fit runs while the capture lands: the NeRF node going away then ends the cycle at once,
    # not after the rest of the capture.
    with own_cell(62) as (group, watcher, start_kit_once):
        joints = TopicRecorder(watcher, JointState, "/joint_states", depth=10000)
        views = TopicRecorder(watcher, CapturedView, CAPTURED_VIEWS_TOPIC, depth=40)
        kit_once = start_kit_once()
        # Past half the views the NeRF node is fitting them.
        assert views.wait_for(lambda landed: len(landed) >= 20, 120.0), "the capture streamed no views"
        assert kit_once.poll() is None, kit_once.communicate()[0]
        nerf = group["nerf_node"]
        killed_at = time.monotonic()
        nerf.signal_group(9)
        out, _ = kit_once.communicate(timeout=30.0)
        elapsed = time.monotonic() - killed_at
        time.sleep(2.0)
        joints.close()
        assert kit_once.returncode == 1 and "FAILURE - fitting:" in out and "[node_left]" in out, out
        assert "/nerf_node" in out, out
        assert elapsed < 10.0, f"took {elapsed:.1f} s to notice"
        late = [t for t in _moving(joints, killed_at) if t > elapsed + 1.0]
        assert not late, f"the capture went on {max(late, default=0):.1f} s after the NeRF node died"
        for name in ("sim_bridge", "capture_node", "executor_node"):
            assert group[name].running(), f"{name} died with the NeRF node"


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
