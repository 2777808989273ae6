"""Benchmark: rendering 121 orthographic views with ray chunks marched on 1, 2, 3 threads.

Run: ``. ./env.sh && python bench/render_workers.py [--fit-seconds 20] [--repeats 2]``.
One block-insertion scene (seed 1, in-distribution) as the capture node takes it, fitted for the
budget; then the 121-view grid (160x320, median depth) rendered with each ``render_workers``,
the settings interleaved ``--repeats`` times so that a drift of the machine's speed hits all
alike. A single march keeps ~1.2 of the 2 cores busy (its small per-step tensor ops run on one
thread); this measures what running chunks side by side recovers. Prints a table, then ONE JSON
line: the median seconds per setting, the speed-up of each over one thread, and whether every
setting rendered the same images as one thread.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "mira_perception" / "test"))

import nerf_cell_scene
from bench_common import machine

from mira_common.views import view_grid
from mira_perception.nerf import FitConfig, fit_scene
from mira_sim_bridge.cell import SimCell


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fit-seconds", type=float, default=20.0)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    with SimCell() as cell:
        cell.reset_task("block-insertion", 1, "in-distribution")
        train = nerf_cell_scene.capture_training_views(cell)
    scene, stats = fit_scene(train, FitConfig(time_budget_s=args.fit_seconds))
    grid = view_grid(11)
    scene.baked()  # bake once, outside the timings
    workers = sorted(set(args.workers) | {1})
    times: dict[int, list[float]] = {w: [] for w in workers}
    reference = None
    identical = {w: True for w in workers}
    for _ in range(args.repeats):
        for w in workers:
            scene.render_workers = w
            t0 = time.perf_counter()
            out = scene.render_orthographic(grid)
            times[w].append(time.perf_counter() - t0)
            if reference is None:
                reference = out
            same = np.array_equal(out.rgb, reference.rgb) and np.array_equal(
                out.depth_m, reference.depth_m, equal_nan=True
            )
            identical[w] = identical[w] and same
            print(f"render_workers {w}: {times[w][-1]:.1f} s", flush=True)
    median = {w: float(np.median(times[w])) for w in workers}
    print(f"\nfit: {stats.iterations} iterations in {stats.elapsed_s:.1f} s; 121 views of 160x320 with depth")
    print("| render_workers | median s | speed-up | same images as 1 |")
    print("|---|---|---|---|")
    for w in workers:
        print(f"| {w} | {median[w]:.1f} | {median[1] / median[w]:.2f} | {identical[w]} |")
    result = {
        "bench": "render_workers",
        "views": len(grid),
        "fit_s": round(stats.elapsed_s, 1),
        "fit_iterations": stats.iterations,
        "render_121_s": {str(w): round(median[w], 2) for w in workers},
        "speedup": {str(w): round(median[1] / median[w], 3) for w in workers},
        "identical": all(identical.values()),
        "repeats": args.repeats,
        "machine": {**machine(), "torch_threads": torch.get_num_threads()},
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
