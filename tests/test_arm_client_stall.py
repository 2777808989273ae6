"""A joint state stream that stops mid-move: the arm client stops the arm and reports what it had
received, and the primitive runner says whether the driver's other stream (the grasp signal) went
on, which tells a stalled state stream from a stalled driver."""

from __future__ import annotations

import threading
import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from trajectory_msgs.msg import JointTrajectory

from mira_common.arm_client import ArmClient
from mira_common.ros_conversions import joint_state_to_msg
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model
from mira_executor.primitive_runner import SuctionClient, motion_failure

TOPICS = "/mira_test/stall"


class Driver:
    """Publishes the arm's state (and a grasp signal) at 50 Hz from a thread, like a driver;
    ``states_for_s`` seconds after start its joint states stop, the grasp signal goes on."""

    def __init__(self, node, states_for_s: float) -> None:
        self.joint_pub = node.create_publisher(JointState, f"{TOPICS}/joint_states", 5)
        self.grasp_pub = node.create_publisher(Bool, f"{TOPICS}/grasped", 5)
        self.trajectories: list[JointTrajectory] = []
        self.sub = node.create_subscription(JointTrajectory, f"{TOPICS}/trajectory", self.trajectories.append, 10)
        self.states_until = None
        self.states_for_s = states_for_s
        self.running = True
        self.thread = threading.Thread(target=self.run, daemon=True)

    def start_states_clock(self) -> None:
        self.states_until = time.monotonic() + self.states_for_s

    def run(self) -> None:
        while self.running:
            if self.states_until is None or time.monotonic() < self.states_until:
                self.joint_pub.publish(joint_state_to_msg(HOME_JOINT_POSITIONS, np.zeros(6), time.time()))
            self.grasp_pub.publish(Bool(data=True))
            time.sleep(0.02)


def test_a_stream_that_stops_mid_move_is_reported_with_what_arrived(client_node):
    driver = Driver(client_node, states_for_s=0.6)
    arm = ArmClient(
        client_node, UR5Model(), joint_states_topic=f"{TOPICS}/joint_states", trajectory_topic=f"{TOPICS}/trajectory"
    )
    suction = SuctionClient(client_node, service=f"{TOPICS}/suction", grasped_topic=f"{TOPICS}/grasped")
    driver.thread.start()
    try:
        assert arm.wait_for_joint_state(10.0) is not None, "no joint states from the test's driver"
        assert suction.wait_for_signal(10.0), "no grasp signal from the test's driver"
        driver.start_states_clock()
        # The driver never follows: without the stall this would fail on its settle time (3 s) instead.
        t0 = time.monotonic()
        result = arm.move_to(HOME_JOINT_POSITIONS + 0.05, 0.5, state_timeout_s=0.5)
        elapsed = time.monotonic() - t0
        assert not result.success and result.states_stopped, result.message
        assert elapsed < 2.0, f"{elapsed:.1f} s: the stall was not what ended the move"
        assert "stopped arriving for 0.5 s" in result.message
        # about 0.6 s at 50 Hz before the stream stopped, and the last one's stamp for the driver's log
        received = int(result.message.split("(")[1].split(" received")[0])
        assert 10 <= received <= 40, result.message
        assert f"stamped {result.final.stamp_s:.3f} s" in result.message
        # the arm was told to stop: an empty trajectory after the move's own
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and not (driver.trajectories and not driver.trajectories[-1].points):
            time.sleep(0.02)
        assert len(driver.trajectories) >= 2 and not driver.trajectories[-1].points
        message = motion_failure(result, suction)
        age = float(message.split("the grasp signal last arrived ")[1].split(" s ago")[0])
        assert age < 0.5, message  # the grasp signal went on: the state stream stalled, not the driver
    finally:
        driver.running = False
        driver.thread.join(2.0)
        client_node.destroy_subscription(driver.sub)
        client_node.destroy_publisher(driver.joint_pub)
        client_node.destroy_publisher(driver.grasp_pub)
