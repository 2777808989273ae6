"""Where a checkpoint places, over the 121-view grid, when the NeRF fits longer than its demonstrations'.

Run: ``. ./env.sh && python bench/no_surface_bias.py --data data/demos/probe-ood [--fit-iterations 200 800]``.
Per stored episode (collect_demos; its capture set), the capture set is fitted again with each budget
(in-process, no graph), the policy node's grid is rendered, and the checkpoint picks and then ranks the
place views by their coarse Transport score (what chooses the place view at inference), once with the
pixels where no surface was hit as rendered (the NeRF's background colour, which longer fits learn)
and once with them mid-grey (``InputConfig.no_surface_rgb``, ``train --no-surface-grey``). Printed
per fit and fill: the background's mean RGB, the chosen place view, its coarse score and the median
over the grid. Ends with one JSON line: per budget and fill, the episodes whose place view is one of
the grid's outermost ring (tilted 45 deg on an axis), and the machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
from bench_common import machine

from mira_common.fit_budget import FitBudget
from mira_common.views import view_grid
from mira_perception.nerf import fit_scene
from mira_policy.episodes import complete_episode_dirs, load_episode
from mira_policy.inference import Policy
from mira_policy.rerender import fit_config, render_views

GRID_K = 11


def on_outer_ring(view_index: int) -> bool:
    row, col = divmod(view_index, GRID_K)
    return row in (0, GRID_K - 1) or col in (0, GRID_K - 1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="episodes with capture sets (collect_demos)")
    ap.add_argument("--checkpoint", type=Path, default=Path("checkpoints/block-insertion-10demos/last.pt"))
    ap.add_argument("--fit-iterations", type=int, nargs="+", default=[200, 800])
    ap.add_argument("--grey", type=float, default=0.5, help="the no-surface RGB of the grey fill")
    args = ap.parse_args()

    paths = complete_episode_dirs(args.data)
    if not paths:
        print(f"no_surface_bias: no episodes in {args.data}")
        return 1
    policy = Policy.from_checkpoint(args.checkpoint)
    as_trained = policy.agent.config
    fills = {"rendered": None, "grey": args.grey}
    first = load_episode(paths[0])
    view = first.views[0]  # the grid the policy node renders, at the demonstrations' size
    grid = view_grid(GRID_K, np.pi / 4, width=view.width, height=view.height, pixel_size_m=view.pixel_size_m)
    outer: dict[str, dict[str, list[bool]]] = {f"{n} it": {f: [] for f in fills} for n in args.fit_iterations}
    print(
        "| seed | fit (PSNR, s from its start to the row) | background RGB | fill | pick view | place view | its coarse score | grid median |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for path in paths:
        ep = load_episode(path, with_capture=True)
        for n in args.fit_iterations:
            t0 = time.monotonic()
            scene, stats = fit_scene(ep.capture, fit_config(FitBudget(iterations=n)))
            render = render_views(scene, grid)
            rgb, depth = render.rgb_uint8(), render.depth_m
            missed = ~np.isfinite(depth)
            background = rgb[missed].mean(0) / 255.0 if missed.any() else np.full(3, np.nan)
            for fill, value in fills.items():
                inputs = dataclasses.replace(as_trained.inputs, no_surface_rgb=value)
                policy.agent.config = dataclasses.replace(as_trained, inputs=inputs)
                prepared = policy.prepare(rgb, depth, grid)
                pick = policy.pick(prepared)
                x = prepared.x
                scores = policy.agent.coarse_place_view_scores(
                    x[pick.view_index : pick.view_index + 1], (pick.u, pick.v), x
                )
                place = policy.place(prepared, pick.view_index, pick.u, pick.v)
                outer[f"{n} it"][fill].append(on_outer_ring(place.view_index))
                print(f"| {ep.seed} | {n} it, {stats.final_psnr_db:.1f} dB, {time.monotonic() - t0:.0f} s | "
                      f"{' '.join(f'{c:.2f}' for c in background)} | {fill} | {pick.view_index} | "
                      f"{place.view_index}{' (outer ring)' if on_outer_ring(place.view_index) else ''} | "
                      f"{float(scores[place.view_index]):.1f} | {float(scores.median()):.1f} |", flush=True)  # fmt: skip
    policy.agent.config = as_trained
    figures = {
        budget: {fill: {"outer_ring_place_views": sum(v), "episodes": len(v)} for fill, v in by_fill.items()}
        for budget, by_fill in outer.items()
    }
    print(json.dumps({"bench": "no_surface_bias", "data": str(args.data), "checkpoint": str(args.checkpoint),
                      "budgets": figures, "episodes": len(paths),
                      "time": time.strftime("%Y-%m-%d %H:%M"), "machine": machine()}))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
