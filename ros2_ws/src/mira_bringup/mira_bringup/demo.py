"""The main job in simulation: bring up the whole cell, run ``kit_once`` on one scene, print the result, stop.

Every node runs in its own process (the ``sim-full`` stack: sim bridge, capture, NeRF, policy with
the shipped checkpoint, executor); the scene is a test seed (odd: never a demonstration). The exit
code is kit_once's: 0 only when the part went in.
"""

from __future__ import annotations

import argparse
import os
import sys

from mira_bringup.processes import NodeProcess, NodeSpec, ProcessGroup, clean_shared_memory
from mira_bringup.stack import stack_with


def demo_nodes(task: str, distribution: str, seed: int, fit_seconds: float) -> list[NodeSpec]:
    overrides: dict[str, dict[str, object]] = {
        "sim_bridge": {"task.name": task, "task.seed": seed, "task.distribution": distribution}
    }
    if fit_seconds > 0:
        overrides["executor_node"] = {"fit_time_budget_s": fit_seconds}
    return stack_with("sim-full", overrides)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="demo", description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="block-insertion", help="task (default: block-insertion)")
    parser.add_argument("--distribution", default="in-distribution", help="in-distribution | out-of-distribution")
    parser.add_argument("--seed", type=int, default=1, help="scene seed (default: 1)")
    parser.add_argument("--fit-seconds", type=float, default=0.0, help="NeRF fit budget (0: the executor's default)")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    print(f"demo: starting the simulated cell ({args.task}, {args.distribution}, seed {args.seed})", flush=True)
    with ProcessGroup(demo_nodes(args.task, args.distribution, args.seed, args.fit_seconds), echo=False) as group:
        try:
            group.wait_ready()
        except RuntimeError as exc:
            print(f"demo: the cell did not start: {exc}", file=sys.stderr)
            return 1
        print("demo: cell ready; running kit_once (capture, NeRF fit, pick, place, execute)", flush=True)
        cycle = NodeProcess(NodeSpec("mira_executor", "kit_once"), echo=True)
        code = cycle.process.wait()
        cycle.stop()
    clean_shared_memory()
    return code


if __name__ == "__main__":
    sys.exit(main())
