"""Shared bits of the benchmarks: the machine they ran on, and starting the cell's processes."""

from __future__ import annotations

import os
import platform
import random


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


def spin_in_background(node_name: str):
    """An rclpy node spun by a background executor; returns (node, spinner): ``spinner.stop()`` before exit."""
    import rclpy

    from mira_common.node_runner import BackgroundSpinner

    rclpy.init()
    node = rclpy.create_node(node_name)
    return node, BackgroundSpinner.for_node(node, num_threads=4)
