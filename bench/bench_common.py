"""Shared bits of the benchmarks: the machine they ran on, the cell's config and DDS domain, and a
part's pose against its goal."""

from __future__ import annotations

import math
import os
import platform
import random

import numpy as np

from mira_common.frames import carried_pose, rotation_angle, tilt_and_twist


def machine() -> dict:
    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            model = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "")
    except OSError:
        pass
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    return {
        "platform": platform.platform(),
        "cpu": model,
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "load_1min_at_end": round(load, 2),
        "speed": machine_speed(),
    }


def machine_speed() -> dict:
    """Two quick readings of how fast this machine is now (the same machine kind has run 2-3x
    slower on some days): pure-Python loop iterations and float32 matrix-multiply throughput of
    one thread. Figures taken on different days compare only with these beside them."""
    import time

    import torch

    t0 = time.perf_counter()
    total = 0
    for i in range(1_000_000):
        total += i
    loop_s = time.perf_counter() - t0
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        a = torch.randn(256, 256)
        t0 = time.perf_counter()
        for _ in range(50):
            a @ a
        matmul_s = time.perf_counter() - t0
    finally:
        torch.set_num_threads(threads)
    return {
        "python_loop_mops": round(1.0 / loop_s, 2),
        "matmul_gflops_1thread": round(50 * 2 * 256**3 / matmul_s / 1e9, 1),
    }


def default_slot_clearance_mm() -> float:
    """block-insertion's slot clearance per side, the task's default (as Ravens' fixture)."""
    from mira_sim_bridge.tasks.block_insertion import SLOT_CLEARANCE_M

    return round(SLOT_CLEARANCE_M * 1e3, 3)


def sim_cell_config(slot_clearance_mm: float):
    """The sim cell's config, with block-insertion's slot built at ``slot_clearance_mm`` per side
    (``--slot-clearance-mm`` of the benches, the task's default unless given)."""
    from mira_sim_bridge.cell import SimCellConfig  # pybullet only for the benches that simulate

    config = SimCellConfig()
    config.task_options["block-insertion"] = {"slot_clearance_m": slot_clearance_mm * 1e-3}
    return config


def private_dds_domain() -> None:
    """Keep DDS on this machine, on a domain of this run's own (before rclpy is imported)."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = os.environ.get("MIRA_BENCH_DOMAIN_ID", str(random.SystemRandom().randint(101, 160)))
    from mira_common.dds_profiles import use_cell_dds_profiles

    use_cell_dds_profiles()  # and for the nodes the bench starts (they inherit the environment)


def spin_in_background(node_name: str):
    """An rclpy node spun by a background executor; returns (node, spinner): ``spinner.stop()`` before exit."""
    import rclpy

    from mira_common.node_runner import BackgroundSpinner

    rclpy.init()
    node = rclpy.create_node(node_name)
    return node, BackgroundSpinner.for_node(node, num_threads=4)


def goal_pose(cell) -> tuple[str, np.ndarray, np.ndarray]:
    """The part the oracle moves, its pose now and where the oracle's answers would put it (the
    goal), in the base frame."""
    oracle = cell.oracle()
    T_base_part = cell.object_poses()[oracle.object_name]
    return oracle.object_name, T_base_part, carried_pose(oracle.T_base_tip_pick, oracle.T_base_tip_place, T_base_part)


def offset_from_goal(T_goal: np.ndarray, T_part: np.ndarray, prefix: str) -> dict[str, float]:
    """A part pose against the goal: offset across and along the goal's z (mm), the angle, and its
    split into tilt (what a slot's floor levels) and twist about the goal's z (what only its walls
    turn), in degrees."""
    offset_goal = T_goal[:3, :3].T @ (T_part[:3, 3] - T_goal[:3, 3])
    R_error = T_goal[:3, :3].T @ T_part[:3, :3]
    tilt, twist = tilt_and_twist(R_error)
    return {
        f"{prefix}_across_mm": float(np.linalg.norm(offset_goal[:2]) * 1e3),
        f"{prefix}_along_mm": float(offset_goal[2] * 1e3),
        f"{prefix}_deg": math.degrees(rotation_angle(R_error)),
        f"{prefix}_tilt_deg": math.degrees(tilt),
        f"{prefix}_twist_deg": math.degrees(twist),
    }


def rigid_transfer_error(
    T_goal: np.ndarray, T_base_part: np.ndarray, T_base_pick: np.ndarray, T_base_place: np.ndarray
) -> dict[str, float]:
    """Where the answers would put the part if it were held exactly at the pick pose, against the
    goal. Separates the answers' geometry from what the physics (descent, release, settling) adds."""
    return offset_from_goal(T_goal, carried_pose(T_base_pick, T_base_place, T_base_part), "transfer")
