"""NeRF memory benchmark: the resident size of a process that fits and renders scene after scene.

    python bench/nerf_memory.py [--cycles 8] [--fit-iterations 100]

What the NeRF node does each kit cycle, in a fresh process per variant: fit the capture node's
30 views of a block-insertion scene (``--fit-iterations``, fewer than the cell's 800 to keep the
run short: the memory pattern is the fit's and the render's, not their length), keep the last
three scenes (the node's ``max_scenes``), render the 121-view grid. The resident size after each
cycle, without and with ``mira_common.freed_memory.release_freed_memory`` after the fit and the
render, as the node calls it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections import OrderedDict
from pathlib import Path

from bench_common import machine


def rss_mb() -> float:
    return int(Path("/proc/self/statm").read_text().split()[1]) * 4096 / 2**20


def run_variant(cycles: int, iterations: int, release: bool) -> list[float]:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "mira_perception" / "test"))
    import nerf_cell_scene

    from mira_common.freed_memory import release_freed_memory
    from mira_common.views import view_grid
    from mira_perception.nerf import FitConfig, fit_scene
    from mira_sim_bridge.cell import SimCell

    with SimCell() as cell:
        cell.reset_task("block-insertion", 1, "in-distribution")
        capture = nerf_cell_scene.capture_training_views(cell)
    scenes: OrderedDict[int, object] = OrderedDict()
    sizes = []
    for k in range(cycles):
        scene, _ = fit_scene(capture, FitConfig(max_iterations=iterations, time_budget_s=1800.0))
        scenes[k] = scene
        while len(scenes) > 3:
            scenes.popitem(last=False)
        if release:
            release_freed_memory()
        rendered = scene.render_orthographic(view_grid())
        del rendered, scene
        if release:
            release_freed_memory()
        sizes.append(rss_mb())
        print(f"{'release' if release else 'plain'} cycle {k + 1}: {sizes[-1]:.0f} MB", file=sys.stderr, flush=True)
    return sizes


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=8)
    parser.add_argument("--fit-iterations", type=int, default=100)
    parser.add_argument("--variant", choices=("plain", "release"), help=argparse.SUPPRESS)  # the child process
    args = parser.parse_args()
    if args.cycles < 2 or args.fit_iterations < 1:
        parser.error("need --cycles >= 2 and --fit-iterations >= 1")
    if args.variant:
        print(json.dumps(run_variant(args.cycles, args.fit_iterations, args.variant == "release")))
        return 0
    sizes = {}
    for variant in ("plain", "release"):
        command = [sys.executable, __file__, "--cycles", str(args.cycles), "--fit-iterations", str(args.fit_iterations)]
        run = subprocess.run([*command, "--variant", variant], capture_output=True, text=True, check=True)
        sizes[variant] = json.loads(run.stdout.strip().splitlines()[-1])
    print("| cycle | resident MB, plain | resident MB, freed memory released |")
    print("|---|---|---|")
    for k, (a, b) in enumerate(zip(sizes["plain"], sizes["release"]), start=1):
        print(f"| {k} | {a:.0f} | {b:.0f} |")
    growth = {v: s[-1] / s[min(2, len(s) - 1)] for v, s in sizes.items()}  # from the 3rd cycle (3 scenes kept)
    print(f"\ngrowth from cycle 3 to {args.cycles}: plain {growth['plain']:.2f}x, released {growth['release']:.2f}x")
    print(
        json.dumps(
            {
                "bench": "nerf_memory",
                "cycles": args.cycles,
                "fit_iterations": args.fit_iterations,
                "plain_rss_mb": [round(v) for v in sizes["plain"]],
                "released_rss_mb": [round(v) for v in sizes["release"]],
                "plain_growth": round(growth["plain"], 3),
                "released_growth": round(growth["release"], 3),
                "machine": machine(),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
