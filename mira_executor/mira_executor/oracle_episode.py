"""Scripted oracle pick-and-place in the sim cell, through the same topics and services as the real cell.

    ros2 run mira_executor oracle_episode --task block-insertion --distribution in-distribution --seed 0

For each seed: reset the task, ask ``/mira_sim/oracle`` for the ground-truth suction poses,
execute the suction primitive over the UR driver topics and ``/mira/suction``, and score
it with ``/mira_sim/evaluate``. Prints one line and one JSON line per episode; exits 0
when every episode succeeded.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import remove_ros_args

from mira_common.arm_client import ArmClient
from mira_common.cell_geometry import DEFAULT_T_FLANGE_TIP
from mira_common.node_runner import node_in_background
from mira_common.ros_conversions import transform_from_msg
from mira_common.service_call import ServiceError, call_service, create_client
from mira_common.suction_primitive import SuctionPrimitiveConfig, cup_turned_primitives
from mira_executor.primitive_runner import SuctionClient, SuctionPrimitiveRunner
from mira_interfaces.srv import EvaluateTask, GetOraclePoses, ResetTask


class OracleEpisodes(Node):
    def __init__(self) -> None:
        super().__init__("oracle_episode")
        self.arm = ArmClient(self, on_demand=True)
        self.suction = SuctionClient(self, on_demand=True)
        self.runner = SuctionPrimitiveRunner(self, self.arm, self.suction, DEFAULT_T_FLANGE_TIP)
        self.reset_client = create_client(self, ResetTask, "/mira_sim/reset_task")
        self.oracle_client = create_client(self, GetOraclePoses, "/mira_sim/oracle")
        self.evaluate_client = create_client(self, EvaluateTask, "/mira_sim/evaluate")

    def run_episode(self, task: str, seed: int, distribution: str) -> dict:
        record: dict = {"task": task, "seed": seed, "distribution": distribution, "success": False}
        t0 = time.monotonic()
        reset = call_service(
            self.reset_client, ResetTask.Request(task=task, seed=seed, distribution=distribution), 30.0, 10.0
        )
        if not reset.success:
            record["message"] = f"reset refused: {reset.message}"
            return record
        oracle = call_service(self.oracle_client, GetOraclePoses.Request(), 30.0)
        if not oracle.success:
            record["message"] = f"oracle refused: {oracle.message}"
            return record
        alternatives = cup_turned_primitives(
            transform_from_msg(oracle.pick_pose), transform_from_msg(oracle.place_pose), SuctionPrimitiveConfig()
        )
        result = self.runner.run_first(alternatives)  # as the executor node runs a cycle's poses
        evaluation = call_service(self.evaluate_client, EvaluateTask.Request(), 10.0)
        record.update(
            success=bool(result.success and evaluation.task_succeeded),
            primitive_ok=result.success,
            message=result.message if not result.success else evaluation.message,
            position_error_mm=round(evaluation.position_error_m * 1e3, 2),
            rotation_error_deg=round(float(np.degrees(evaluation.rotation_error_rad)), 2),
            wall_s=round(time.monotonic() - t0, 2),
        )
        return record


def main(argv: list[str] | None = None) -> int:
    args_in = remove_ros_args(sys.argv if argv is None else argv)[1:]
    parser = argparse.ArgumentParser(prog="oracle_episode", description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="block-insertion", help="task name (default: block-insertion)")
    parser.add_argument("--distribution", default="in-distribution", help="in-distribution | out-of-distribution")
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument("--episodes", type=int, default=1, help="number of consecutive seeds to run")
    args = parser.parse_args(args_in)
    successes = 0
    try:
        with node_in_background(OracleEpisodes, argv) as node:
            for seed in range(args.seed, args.seed + args.episodes):
                try:
                    record = node.run_episode(args.task, seed, args.distribution)
                except ServiceError as exc:
                    record = {"task": args.task, "seed": seed, "distribution": args.distribution, "success": False}
                    record["message"] = str(exc)
                successes += record["success"]
                verdict = "SUCCESS" if record["success"] else "FAILURE"
                print(
                    f"{args.task} {args.distribution} seed {seed}: {verdict} - {record.get('message', '')}", flush=True
                )
                print(json.dumps(record), flush=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    print(f"oracle: {successes}/{args.episodes} succeeded", flush=True)
    return 0 if successes == args.episodes else 1


if __name__ == "__main__":
    sys.exit(main())
