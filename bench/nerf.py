"""Benchmark of mira_perception.nerf on the sim cell's task scenes: quality against fit time, and render speed.

Run: ``. ./env.sh && python bench/nerf.py [--fit-seconds 10 20 60] [--fit-iterations 800] [--scenes 1:in-distribution]``.
Scenes are the sim bridge's block-insertion layouts (``layouts.reset_solvable_task``); the 30 training views
are the capture node's planned circle (``nerf_cell_scene``: the arm at each IK solution, the image and
the camera's pose as recorded), 5 held-out views lie midway between them on the circle. Ground truth
is pybullet's orthographic RGB and depth (160x320, 3.125 mm pixels): top-down and roll 20 / pitch -30 deg.
Depth errors are over every pixel inside the field's box that the ground truth and the fit both
hit, and over object pixels (surface more than 5 mm above the table). Budgets are of time
(``--fit-seconds``) and of iterations (``--fit-iterations``, by default the cell's own fit, with
the node's time limit as a guard); ``--stream-view-s`` adds, for each iteration budget, the fit as the
graph runs it, while the views land one every so many seconds (``fit_stream``: it starts once
half of them are in; 0.45 s is the sim cell's capture pace, about 2 s a real arm's), with the time
it takes after the last view (``after_capture_s``). Prints one row per (budget, scene), a table of means per budget
(the quality-against-time curve), then ONE JSON line: its main figures for the longest time budget
(the largest iteration budget if no time budget is asked), ``iteration_curve`` for the others
(means over scenes). ``--haze-opacity`` renders every fit again with each render-time
haze threshold (``BakedField``) and times 121 views with each: what dropping faint cells costs in
quality and gains in speed; the JSON's main figures are those of ``FitConfig``'s default.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "mira_perception" / "test"))

import nerf_cell_scene
from bench_common import machine

from mira_common.fit_budget import DEFAULT_FIT_ITERATIONS, ITERATION_FIT_TIME_LIMIT_S
from mira_common.views import orthographic_view, view_grid
from mira_perception.nerf import FitConfig, fit_scene
from mira_perception.nerf.trainer import fit_stream
from mira_perception.nerf.view_stream import ViewStream
from mira_sim_bridge.cell import SimCell
from mira_sim_bridge.layouts import reset_solvable_task

OBJECT_HEIGHT_M = 0.005


def psnr_db(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) / 255.0 - b.astype(np.float64) / 255.0) ** 2)
    return float(-10.0 * np.log10(max(mse, 1e-12)))


def surface_points(view, depth_m: np.ndarray) -> np.ndarray:
    h, w = depth_m.shape
    uu, vv = np.meshgrid(np.arange(w), np.arange(h))
    local = np.stack([(uu - view.cx) * view.pixel_size_m, (vv - view.cy) * view.pixel_size_m, depth_m], -1)
    return local @ view.T_base_view[:3, :3].T + view.T_base_view[:3, 3]


def make_scene(cell: SimCell, seed: int, distribution: str) -> dict:
    reset_solvable_task(cell, "block-insertion", seed, distribution)
    views = [orthographic_view(0.0, 0.0), orthographic_view(np.deg2rad(20), np.deg2rad(-30))]
    gt = [cell.render_orthographic(v.T_base_view, v.width, v.height, v.pixel_size_m, v.near_m, v.far_m) for v in views]
    return {
        "name": f"{seed}:{distribution}",
        "train": nerf_cell_scene.capture_training_views(cell),
        "held": nerf_cell_scene.capture_heldout_views(cell, 5),
        "views": views,
        "gt_rgb": [g[0] for g in gt],
        "gt_depth": [g[1] for g in gt],
    }


def evaluate(scene, data: dict) -> dict:
    held = data["held"]
    ks = held.intrinsics.scaled(0.5)
    rendered = scene.render_perspective(held.T_base_camera, ks).rgb_uint8()
    truth = [cv2.resize(im, (ks.width, ks.height), interpolation=cv2.INTER_AREA) for im in held.images]
    r = scene.render_orthographic(data["views"])
    lo, hi = np.array(scene.field.box.lo), np.array(scene.field.box.hi)
    errs, obj_errs, hits = [], [], []
    for i, view in enumerate(data["views"]):
        gd = data["gt_depth"][i]
        pts = surface_points(view, gd)
        inside = np.all((pts > lo + 1e-3) & (pts < hi - 1e-3), -1) & (gd < view.far_m - 1e-4)
        obj = inside & (pts[..., 2] > OBJECT_HEIGHT_M)
        err = np.abs(r.depth_m[i] - gd) * 1e3
        hit = r.mask[i]
        errs.append(err[inside & hit])
        obj_errs.append(err[obj & hit])
        hits.append((inside & hit).sum() / max(inside.sum(), 1))
    e, eo = np.concatenate(errs), np.concatenate(obj_errs)
    return {
        "heldout_psnr_db": float(np.mean([psnr_db(a, b) for a, b in zip(rendered, truth)])),
        "ortho_psnr_db": float(np.mean([psnr_db(a, b) for a, b in zip(r.rgb_uint8(), data["gt_rgb"])])),
        "depth_median_mm": float(np.median(e)),
        "depth_p90_mm": float(np.percentile(e, 90)),
        "object_depth_median_mm": float(np.median(eo)) if eo.size else float("nan"),
        "object_depth_p90_mm": float(np.percentile(eo, 90)) if eo.size else float("nan"),
        "hit_fraction": float(np.mean(hits)),
    }


def streamed_fit(capture, config: FitConfig, view_s: float):
    """(scene, stats, seconds from the last view to the fitted scene): the views land one every
    ``view_s`` seconds from a thread while the fit runs."""
    stream = ViewStream(len(capture))
    landed: list[float] = []

    def land() -> None:
        for i in range(len(capture)):
            time.sleep(view_s)
            stream.add(capture.images[i], capture.T_base_camera[i], capture.intrinsics)
            landed.append(time.perf_counter())
        stream.finish()

    feeder = threading.Thread(target=land, daemon=True)
    feeder.start()
    scene, stats = fit_stream(stream, config)
    feeder.join()
    return scene, stats, time.perf_counter() - landed[-1]


COLUMNS = ("heldout_psnr_db", "ortho_psnr_db", "depth_median_mm", "object_depth_median_mm", "object_depth_p90_mm",
           "hit_fraction")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fit-seconds", type=float, nargs="*", default=[10.0, 20.0, 60.0], help="fit budgets (s)")
    ap.add_argument("--fit-iterations", type=int, nargs="*", default=[DEFAULT_FIT_ITERATIONS],
                    help="fit budgets (iterations; default the cell's)")  # fmt: skip
    ap.add_argument("--scenes", nargs="+", default=["1:in-distribution", "3:out-of-distribution"],
                    help="seed:distribution of each block-insertion scene")  # fmt: skip
    ap.add_argument("--stream-view-s", type=float, nargs="*", default=[],
                    help="also fit each iteration budget while views land this many seconds apart")  # fmt: skip
    ap.add_argument("--no-render-bench", action="store_true", help="skip timing 121 views")
    ap.add_argument("--device", default=None, help="torch device (default: CUDA when present)")
    ap.add_argument("--haze-opacity", type=float, nargs="+", default=None,
                    help="render-time haze thresholds to compare (default: 0 and FitConfig's)")  # fmt: skip
    args = ap.parse_args()
    # (label, FitConfig fields): time budgets, then iteration budgets under the node's time guard.
    # (label, FitConfig fields, seconds between landing views or None for a fit of the whole capture)
    budgets = [(f"{b:g} s", {"time_budget_s": b}, None) for b in sorted(args.fit_seconds)] + [
        (
            f"{n} it{'' if v is None else f' {v:g}s/v'}",
            {"max_iterations": n, "time_budget_s": ITERATION_FIT_TIME_LIMIT_S},
            v,
        )
        for n in sorted(args.fit_iterations)
        for v in [None, *sorted(args.stream_view_s)]
    ]
    if not budgets:
        ap.error("give at least one of --fit-seconds and --fit-iterations")
    main_label = f"{max(args.fit_seconds):g} s" if args.fit_seconds else f"{max(args.fit_iterations)} it"
    default_haze = FitConfig().render_haze_opacity
    hazes = sorted(set(args.haze_opacity if args.haze_opacity is not None else [0.0, default_haze]))
    if default_haze not in hazes:
        hazes.append(default_haze)
    with SimCell() as cell:
        scenes = [make_scene(cell, int(s.split(":")[0]), s.split(":")[1]) for s in args.scenes]

    rows = []
    print(f"{'budget':>15} {'fit s':>6} {'after':>6} {'iters':>6} {'scene':>22} {'haze':>6} {'render occ':>10} "
          + " ".join(f"{c[:14]:>14}" for c in COLUMNS))  # fmt: skip
    for label, budget, view_s in budgets:
        for data in scenes:
            config = FitConfig(**budget, device=args.device)
            if view_s is None:
                scene, stats = fit_scene(data["train"], config)
                after_capture_s = stats.elapsed_s
            else:
                scene, stats, after_capture_s = streamed_fit(data["train"], config, view_s)
            for haze in hazes:
                scene.haze_opacity = haze  # rebakes
                row = {
                    "budget": label,
                    "haze_opacity": haze,
                    "fit_s": stats.elapsed_s,
                    "after_capture_s": after_capture_s,
                    "iterations": stats.iterations,
                    "render_occupancy": scene.render_occupancy().fraction,
                    **evaluate(scene, data),
                }
                rows.append(row)
                print(f"{label:>15} {stats.elapsed_s:6.1f} {after_capture_s:6.1f} {stats.iterations:6d} {data['name']:>22} {haze:6.3f} "
                      f"{row['render_occupancy']:10.3f} " + " ".join(f"{row[c]:14.2f}" for c in COLUMNS),
                      flush=True)  # fmt: skip
            last_scene, device = scene, stats.device

    print("\nquality against fit budget (means over scenes)")
    print(f"{'budget':>15} {'fit s':>6} {'after':>6} {'haze':>6} " + " ".join(f"{c[:14]:>14}" for c in COLUMNS))
    means: dict[tuple[str, float], dict[str, float]] = {}
    for label, _, _ in budgets:
        for haze in hazes:
            sel = [r for r in rows if r["budget"] == label and r["haze_opacity"] == haze]
            keys = ("fit_s", "after_capture_s", "iterations", "render_occupancy", *COLUMNS)
            m = means[label, haze] = {k: float(np.mean([r[k] for r in sel])) for k in keys}
            print(
                f"{label:>15} {m['fit_s']:6.1f} {m['after_capture_s']:6.1f} {haze:6.3f} "
                + " ".join(f"{m[c]:14.2f}" for c in COLUMNS)
            )

    render_s: dict[float, float] = {}
    if not args.no_render_bench:
        grid = view_grid(11)
        for haze in hazes:
            last_scene.haze_opacity = haze  # rebakes: the bake of the render grids is timed too
            t0 = time.perf_counter()
            out = last_scene.render_orthographic(grid)
            render_s[haze] = time.perf_counter() - t0
            print(f"\n121 orthographic views {grid[0].height}x{grid[0].width} with depth, haze {haze:.3f}: "
                  f"{render_s[haze]:.1f} s ({out.mask.mean():.2f} of pixels hit)")  # fmt: skip
    longest = means[main_label, default_haze]
    result = {
        "bench": "nerf",
        **{k: round(v, 3) for k, v in longest.items()},
        "haze_opacity": default_haze,
        "render_121_s": round(render_s[default_haze], 2) if default_haze in render_s else None,
        "scenes": args.scenes,
        "budget": main_label,
        "curve": {
            str(b): {k: round(v, 2) for k, v in means[f"{b:g} s", default_haze].items()}
            for b in sorted(args.fit_seconds)
        },
        "iteration_curve": {
            str(n): {k: round(v, 2) for k, v in means[f"{n} it", default_haze].items()}
            for n in sorted(args.fit_iterations)
        },
        "streamed": {  # budget -> seconds between views -> means
            str(n): {
                f"{v:g}": {k: round(x, 2) for k, x in means[f"{n} it {v:g}s/v", default_haze].items()}
                for v in sorted(args.stream_view_s)
            }
            for n in sorted(args.fit_iterations)
        },
        "haze": {
            str(h): {
                **{k: round(v, 3) for k, v in means[main_label, h].items()},
                "render_121_s": round(render_s[h], 2) if h in render_s else None,
            }
            for h in hazes
        },
        "machine": {**machine(), "torch_threads": torch.get_num_threads(), "device": device},
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
