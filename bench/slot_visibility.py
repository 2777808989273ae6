"""Whether the rendered depth shows which way the slot's L points: the cue the place's rotation needs.

Run: ``. ./env.sh && python bench/slot_visibility.py --data data/demos/bi-slot9-it200 [--fit-iterations 400 800]``.
Per block-insertion episode, in the demonstrated place view: the relief (``mira_policy.inputs.relief``:
the depth's mean over 15 px minus itself, zero on any plane) of the NeRF depth and of pybullet's
ground-truth depth of the same view (the scene rebuilt from the episode's seed), in a square of
``--half-px`` around the place label. The NeRF patch turned by 0, 90, 180 and 270 deg is correlated
with the ground truth's: where the 0 deg correlation is high and clearly above the others, the render
shows the L's orientation; where all four are low, the outlines of fixture and stand (square, alike
at every quarter turn) are all a network can match. ``--fit-iterations`` fits the episode's capture
set again with those budgets (in-process, no graph) and measures each fit's render the same way.
Prints a table and ends with one JSON line (per budget: median 0 deg correlation, episodes where it
is above ``--shown`` and the highest of the four; and the machine).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from bench_common import machine, sim_cell_config

from mira_common.fit_budget import FitBudget
from mira_perception.nerf import fit_scene
from mira_policy.episodes import complete_episode_dirs, load_episode
from mira_policy.inputs import relief
from mira_policy.rerender import fit_config, render_views


def patch_relief(depth_m: np.ndarray, u: int, v: int, half_px: int, window_px: int) -> np.ndarray:
    """The relief in the (2 half + 1)^2 square at (u, v); rays that hit nothing read as the median depth."""
    d = np.asarray(depth_m, dtype=np.float32).copy()
    around = d[max(v - 2 * half_px, 0) : v + 2 * half_px + 1, max(u - 2 * half_px, 0) : u + 2 * half_px + 1]
    d[~np.isfinite(d)] = np.nanmedian(around)
    r = relief(torch.from_numpy(d)[None], window_px)[0].numpy()
    return r[v - half_px : v + half_px + 1, u - half_px : u + half_px + 1]


def turn_correlations(rendered: np.ndarray, truth: np.ndarray) -> list[float]:
    """Correlation of ``rendered`` turned by 0, 1, 2, 3 quarter turns with ``truth`` (square patches)."""
    return [float(np.corrcoef(np.rot90(rendered, k).ravel(), truth.ravel())[0, 1]) for k in range(4)]


def shown(correlations: list[float], threshold: float) -> bool:
    return correlations[0] >= threshold and correlations[0] == max(correlations)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="block-insertion episodes (collect_demos)")
    ap.add_argument("--fit-iterations", type=int, nargs="*", default=[], help="also refit with these budgets")
    ap.add_argument("--seeds", type=int, nargs="*", default=None, help="only these episodes")
    ap.add_argument("--half-px", type=int, default=22, help="half size of the square (22 px: 69 mm)")
    ap.add_argument("--window-px", type=int, default=15, help="the relief's window")
    ap.add_argument("--shown", type=float, default=0.4, help="0 deg correlation that counts as shown")
    args = ap.parse_args()

    from mira_sim_bridge.cell import SimCell  # pybullet only when measuring

    paths = complete_episode_dirs(args.data)
    if not paths:
        print(f"slot_visibility: no episodes in {args.data}")
        return 1
    cell = None
    budgets = ["stored", *(f"{n} it" for n in args.fit_iterations)]
    per_budget: dict[str, list[list[float]]] = {b: [] for b in budgets}
    print("| seed | " + " | ".join(f"{b}: corr 0/90/180/270 deg" for b in budgets) + " |")
    print("|---|" + "---|" * len(budgets))
    for path in paths:
        ep = load_episode(path, with_capture=bool(args.fit_iterations))
        if args.seeds is not None and ep.seed not in args.seeds:
            continue
        if ep.task != "block-insertion":
            print(f"slot_visibility: {path} is {ep.task}, not block-insertion")
            return 1
        if cell is None:
            cell = SimCell(sim_cell_config(float(ep.info.get("slot_clearance_mm", 3.0))))
        cell.reset_task(ep.task, ep.seed, ep.distribution)
        i = ep.place.view_index
        view = ep.views[i]
        _, truth_depth = cell.render_orthographic(
            view.T_base_view, view.width, view.height, view.pixel_size_m, view.near_m, view.far_m
        )
        u, v = ep.place.pixel()
        truth = patch_relief(truth_depth, u, v, args.half_px, args.window_px)
        renders = {"stored": ep.depth_m[i]}
        for n in args.fit_iterations:
            scene, _ = fit_scene(ep.capture, fit_config(FitBudget(iterations=n)))
            renders[f"{n} it"] = render_views(scene, [view]).depth_m[0]
        cells = []
        for b in budgets:
            c = turn_correlations(patch_relief(renders[b], u, v, args.half_px, args.window_px), truth)
            per_budget[b].append(c)
            cells.append(" / ".join(f"{x:.2f}" for x in c) + (" (shown)" if shown(c, args.shown) else ""))
        print(f"| {ep.seed} | " + " | ".join(cells) + " |", flush=True)
    figures = {
        b: {
            "median_corr_0deg": round(statistics.median(c[0] for c in cs), 3),
            "shown": sum(shown(c, args.shown) for c in cs),
            "episodes": len(cs),
        }
        for b, cs in per_budget.items()
        if cs
    }
    print(json.dumps({"bench": "slot_visibility", "data": str(args.data), "half_px": args.half_px,
                      "window_px": args.window_px, "shown_threshold": args.shown, "budgets": figures,
                      "time": time.strftime("%Y-%m-%d %H:%M"), "machine": machine()}))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
