"""The main job in simulation: bring up the cell, run one pick-and-place, print the result, stop.

For now the pick-and-place is the scripted oracle (ground-truth poses from the simulator),
executed through the same topics and services as the real cell.
"""

from __future__ import annotations

import argparse
import os
import sys

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeProcess, NodeSpec, ProcessGroup, clean_shared_memory


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="demo", description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="block-insertion", help="task (default: block-insertion)")
    parser.add_argument("--distribution", default="in-distribution", help="in-distribution | out-of-distribution")
    parser.add_argument("--seed", type=int, default=1, help="scene seed (default: 1)")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    params = [config_file("cell.yaml")]
    bridge = NodeSpec("mira_sim_bridge", "sim_bridge", "sim_bridge", parameter_files=params)
    with ProcessGroup([bridge], echo=False) as group:
        try:
            group.wait_ready()
        except RuntimeError as exc:
            print(f"demo: the sim bridge did not start: {exc}", file=sys.stderr)
            return 1
        print("demo: sim cell ready; running the oracle pick-and-place", flush=True)
        episode = NodeProcess(
            NodeSpec(
                "mira_executor",
                "oracle_episode",
                arguments=["--task", args.task, "--distribution", args.distribution, "--seed", str(args.seed)],
            ),
            echo=False,
        )
        code = episode.process.wait()
        episode.stop()
        for line in episode.lines:
            if not line.startswith("{"):
                print(line)
    clean_shared_memory()
    return code


if __name__ == "__main__":
    sys.exit(main())
