"""Oracle benchmark: scripted ground-truth pick-and-place through the cell's topics and services.

    python bench/oracle.py [--episodes 20] [--speed 4] [--tasks block-insertion place-red-in-green]

Proves the tasks are solvable and their success checks right: for every task and pose
distribution, `ros2 run mira_executor oracle_episode` runs seeds 0..N-1 against the sim
bridge (separate processes, real DDS), and the success rate is tabulated.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from bench_common import machine, private_dds_domain

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeProcess, NodeSpec, ProcessGroup

DISTRIBUTIONS = ("in-distribution", "out-of-distribution")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20, help="seeds per task and distribution (from 0)")
    parser.add_argument("--speed", type=float, default=4.0, help="simulated seconds per wall second")
    parser.add_argument("--tasks", nargs="+", default=["block-insertion", "place-red-in-green"])
    args = parser.parse_args()
    private_dds_domain()  # before any node or rclpy starts
    bridge = NodeSpec(
        "mira_sim_bridge",
        "sim_bridge",
        "sim_bridge",
        parameter_files=[config_file("cell.yaml")],
        parameters={"speed": args.speed, "joint_state_rate_hz": 50.0, "task.name": ""},
    )
    results: dict[tuple[str, str], list[dict]] = {}
    t_start = time.monotonic()
    with ProcessGroup([bridge], echo=False) as group:
        try:
            group.wait_ready()
        except RuntimeError as exc:
            print(exc, file=sys.stderr)
            return 1
        for task in args.tasks:
            for distribution in DISTRIBUTIONS:
                episode = NodeProcess(
                    NodeSpec(
                        "mira_executor",
                        "oracle_episode",
                        arguments=["--task", task, "--distribution", distribution, "--episodes", str(args.episodes)],
                    ),
                    echo=False,
                )
                episode.process.wait()
                episode.stop()
                records = [json.loads(line) for line in episode.lines if line.startswith("{")]
                results[(task, distribution)] = records
                for r in records:
                    if not r["success"]:
                        print(f"  failed: {task} {distribution} seed {r['seed']}: {r.get('message', '')}", flush=True)
                ok = sum(r["success"] for r in records)
                print(f"{task:20s} {distribution:20s} {ok}/{len(records)}", flush=True)
    wall = time.monotonic() - t_start
    print()
    print("| task | distribution | successes | rate | median episode wall s |")
    print("|---|---|---|---|---|")
    figures = {}
    for (task, distribution), records in results.items():
        ok = sum(r["success"] for r in records)
        walls = sorted(r.get("wall_s", 0.0) for r in records)
        median = walls[len(walls) // 2] if walls else 0.0
        rate = ok / max(1, len(records))
        print(f"| {task} | {distribution} | {ok}/{len(records)} | {100 * rate:.0f} % | {median:.1f} |")
        figures[f"{task}/{distribution}"] = {"successes": ok, "episodes": len(records), "success_rate": round(rate, 3)}
    total_ok = sum(v["successes"] for v in figures.values())
    total = sum(v["episodes"] for v in figures.values())
    print(f"\n{total_ok}/{total} oracle episodes succeeded in {wall:.0f} s wall (sim speed x{args.speed:g})")
    line = {
        "bench": "oracle",
        "episodes_per_setting": args.episodes,
        "speed": args.speed,
        "results": figures,
        "successes": total_ok,
        "episodes": total,
        "success_rate": round(total_ok / max(1, total), 3),
        "wall_s": round(wall, 1),
        "machine": machine(),
    }
    print(json.dumps(line))
    return 0


if __name__ == "__main__":
    sys.exit(main())
