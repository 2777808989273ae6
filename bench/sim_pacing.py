"""The sim cell's pacing: oracle pick-and-place while the simulator is starved, the world pausing or catching up.

    python bench/sim_pacing.py [--episodes 10] [--seed 500] [--max-lag-s 0.25 1000] [--load-processes 2]

The sim bridge steps physics in real time; when it falls behind (its own camera renders, 0.1-0.2 s
each while the arm moves and someone watches the camera; other processes taking the CPU) it
either catches up by running steps back to back, so that in simulated time every reaction of the
graph to the cell comes late, or pauses the world beyond ``max_lag_s`` (the shipped 0.25 s). For
each ``--max-lag-s`` (1000: never pause, catch up on everything) this runs the same oracle
episodes (``ros2 run mira_executor oracle_episode``: the executor's primitive runner over the
cell's topics, at speed 1) with a wrist-camera subscriber open, as a console page's live camera,
and ``--load-processes`` bursty CPU hogs (busy 0.3 s in every 0.6 s), and tabulates successes and
the seated part's position and rotation error. Ends with a table and one JSON line: per setting
the successes, median and worst errors, the world's paused seconds, and the machine.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import sys
import time

from bench_common import machine, private_dds_domain, spin_in_background

from mira_bringup.executables import config_file
from mira_bringup.processes import NodeProcess, NodeSpec, ProcessGroup

HOG = "import time\nwhile True:\n    t = time.monotonic()\n    while time.monotonic() - t < 0.3: pass\n    time.sleep(0.3)\n"
PAUSED = re.compile(r"\(([0-9.]+) s in all\)")


def run_setting(max_lag_s: float, seeds: range, task: str, distribution: str) -> dict:
    bridge = NodeSpec(
        "mira_sim_bridge",
        "sim_bridge",
        "sim_bridge",
        parameter_files=[config_file("cell.yaml")],
        parameters={"max_lag_s": max_lag_s, "task.name": ""},
    )
    with ProcessGroup([bridge], echo=False) as group:
        group.wait_ready()
        episode = NodeProcess(
            NodeSpec(
                "mira_executor",
                "oracle_episode",
                arguments=[
                    "--task",
                    task,
                    "--distribution",
                    distribution,
                    "--seed",
                    str(seeds.start),
                    "--episodes",
                    str(len(seeds)),
                ],
            ),
        )  # echoed: one line per episode as it ends
        episode.process.wait()
        episode.stop()
        paused = [float(m.group(1)) for line in group.nodes["sim_bridge"].lines for m in PAUSED.finditer(line)]
    records = [json.loads(line) for line in episode.lines if line.startswith("{")]
    position_mm = [r["position_error_mm"] for r in records if "position_error_mm" in r]
    rotation_deg = [r["rotation_error_deg"] for r in records if "rotation_error_deg" in r]
    return {
        "max_lag_s": max_lag_s,
        "episodes": len(records),
        "successes": sum(r["success"] for r in records),
        "median_position_error_mm": round(statistics.median(position_mm), 2) if position_mm else None,
        "worst_position_error_mm": max(position_mm) if position_mm else None,
        "median_rotation_error_deg": round(statistics.median(rotation_deg), 2) if rotation_deg else None,
        "worst_rotation_error_deg": max(rotation_deg) if rotation_deg else None,
        "paused_s": paused[-1] if paused else 0.0,
        "failures": {r["seed"]: r.get("message", "") for r in records if not r["success"]},
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10, help="oracle episodes per setting")
    parser.add_argument("--seed", type=int, default=500, help="first seed (the same seeds for every setting)")
    parser.add_argument("--task", default="block-insertion")
    parser.add_argument("--distribution", default="in-distribution")
    parser.add_argument("--max-lag-s", type=float, nargs="+", default=[0.25, 1000.0], help="settings compared")
    parser.add_argument("--load-processes", type=int, default=2, help="bursty CPU hogs beside the cell")
    parser.add_argument("--no-camera-watcher", action="store_true", help="no wrist-camera subscriber")
    args = parser.parse_args()
    private_dds_domain()  # before any node or rclpy starts
    seeds = range(args.seed, args.seed + args.episodes)
    watcher = spinner = None
    frames: list[float] = []  # arrival times of the watcher's frames
    if not args.no_camera_watcher:
        from sensor_msgs.msg import Image

        watcher, spinner = spin_in_background("sim_pacing_camera_watcher")
        watcher.create_subscription(Image, "/wrist_camera/image_raw", lambda _msg: frames.append(time.monotonic()), 5)
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(args.load_processes)]
    results = []
    t_start = time.monotonic()
    try:
        for max_lag_s in args.max_lag_s:
            results.append(run_setting(max_lag_s, seeds, args.task, args.distribution))
            r = results[-1]
            print(
                f"max_lag_s {max_lag_s:g}: {r['successes']}/{r['episodes']}, paused {r['paused_s']:.1f} s", flush=True
            )
    finally:
        for hog in hogs:
            hog.kill()
        if spinner is not None:
            spinner.stop()
    print()
    print(
        f"{args.task} {args.distribution}, seeds {seeds.start}-{seeds.stop - 1}, camera watcher "
        f"{'off' if args.no_camera_watcher else 'on'}, {args.load_processes} bursty CPU hogs"
    )
    print(
        "| max_lag_s | successes | position error mm (median / worst) | rotation error deg (median / worst) | world paused s |"
    )
    print("|---|---|---|---|---|")
    for r in results:
        print(
            f"| {r['max_lag_s']:g} | {r['successes']}/{r['episodes']} | {r['median_position_error_mm']} / "
            f"{r['worst_position_error_mm']} | {r['median_rotation_error_deg']} / {r['worst_rotation_error_deg']} | "
            f"{r['paused_s']:.1f} |"
        )
    line = {
        "bench": "sim_pacing",
        "task": args.task,
        "distribution": args.distribution,
        "seeds": list(seeds),
        "camera_watcher": not args.no_camera_watcher,
        "camera_frames_received": len(frames),
        "load_processes": args.load_processes,
        "settings": results,
        "wall_s": round(time.monotonic() - t_start, 1),
        "machine": machine(),
    }
    print(json.dumps(line))
    return 0


if __name__ == "__main__":
    sys.exit(main())
