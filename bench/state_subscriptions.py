"""What holding the cell's 100 Hz state topics costs a process, by executor.

    python bench/state_subscriptions.py [--seconds 10]

A publisher process sends ``/joint_states`` and ``/mira/suction/grasped`` at 100 Hz each, as
the bridge and a UR driver do. This process then spins a node for ``--seconds`` in each setting
and measures its own CPU time over that window (all threads): no subscription; both topics
subscribed, on the project's ``PooledExecutor``; the same on rclpy's ``MultiThreadedExecutor``.
The figure decides whether idle nodes must drop the subscriptions between moves
(``mira_common.on_demand_subscription``). Ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

from bench_common import machine, private_dds_domain

PUBLISHER = """
import time, rclpy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from mira_common.ur5 import UR5_JOINT_NAMES
rclpy.init()
node = rclpy.create_node("state_publisher_100hz")
joints = node.create_publisher(JointState, "/joint_states", 10)
grasped = node.create_publisher(Bool, "/mira/suction/grasped", 10)
print("ready", flush=True)
next_s = time.monotonic()
while True:
    joints.publish(JointState(name=list(UR5_JOINT_NAMES), position=[0.0] * 6, velocity=[0.0] * 6))
    grasped.publish(Bool(data=False))
    next_s += 0.01
    time.sleep(max(0.0, next_s - time.monotonic()))
"""


def cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def measure(setting: str, seconds: float) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import MultiThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool

    from mira_common.node_runner import BackgroundSpinner
    from mira_common.pooled_executor import PooledExecutor

    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node(f"state_reader_{setting}", context=context)
    received = [0]

    def count(_msg) -> None:
        received[0] += 1

    if setting != "none":
        node.create_subscription(JointState, "/joint_states", count, 10)
        node.create_subscription(Bool, "/mira/suction/grasped", count, 10)
    executor = (
        MultiThreadedExecutor(4, context=context) if setting == "multithreaded" else PooledExecutor(4, context=context)
    )
    executor.add_node(node)
    spinner = BackgroundSpinner(executor)
    time.sleep(2.0)  # matched and flowing
    c0, t0, n0 = cpu_s(), time.monotonic(), received[0]
    time.sleep(seconds)
    c1, t1, n1 = cpu_s(), time.monotonic(), received[0]
    spinner.stop()
    node.destroy_node()
    rclpy.shutdown(context=context)
    return {
        "setting": setting,
        "cpu_percent": round(100.0 * (c1 - c0) / (t1 - t0), 1),
        "messages_per_s": round((n1 - n0) / (t1 - t0), 1),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="measuring window per setting")
    args = parser.parse_args()
    if args.seconds <= 0:
        parser.error("--seconds must be positive")
    private_dds_domain()
    publisher = subprocess.Popen([sys.executable, "-c", PUBLISHER], stdout=subprocess.PIPE, text=True)
    try:
        assert publisher.stdout.readline().strip() == "ready"
        rows = [measure(setting, args.seconds) for setting in ("none", "pooled", "multithreaded")]
    finally:
        publisher.kill()
        publisher.wait(10)
    print("| setting | CPU of this process | messages received per s (200 sent) |")
    print("|---|---|---|")
    for row in rows:
        print(f"| {row['setting']} | {row['cpu_percent']} % | {row['messages_per_s']} |")
    by = {row["setting"]: row for row in rows}
    print(json.dumps({
        "bench": "state_subscriptions",
        "seconds": args.seconds,
        "idle_cpu_percent": by["none"]["cpu_percent"],
        "pooled_cpu_percent": by["pooled"]["cpu_percent"],
        "multithreaded_cpu_percent": by["multithreaded"]["cpu_percent"],
        "pooled_messages_per_s": by["pooled"]["messages_per_s"],
        "multithreaded_messages_per_s": by["multithreaded"]["messages_per_s"],
        "machine": machine(),
    }))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
