"""Benchmark of mira_perception.nerf on a pybullet tabletop: quality against fit time, and render speed.

Run: ``. ./env.sh && python bench/nerf.py [--fit-seconds 15 30 60]``. Prints a table, then ONE
JSON line (for the longest budget). Held-out PSNR is on 5 perspective views between the 30
training views, at the training resolution (320x240, area-downsampled ground truth).
Orthographic metrics are against pybullet's orthographic renders (160x320, 3.125 mm pixels):
top-down, roll 20 deg / pitch -30 deg and roll -30 / pitch 20; depth errors over all pixels
the field and the ground truth both hit, and on object pixels (not the table).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "mira_perception" / "test"))

import nerf_sim_scene

from mira_common.camera import CameraIntrinsics
from mira_common.views import orthographic_view, view_grid
from mira_perception.nerf import FitConfig, fit_scene


def psnr_db(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) / 255.0 - b.astype(np.float64) / 255.0) ** 2)
    return float(-10.0 * np.log10(max(mse, 1e-12)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fit-seconds", type=float, nargs="+", default=[60.0], help="fit budgets to try (s)")
    ap.add_argument("--depth", choices=("median", "expected", "both"), default="both", help="depth estimator")
    ap.add_argument("--no-render-bench", action="store_true", help="skip timing 121 views")
    ap.add_argument("--device", default=None, help="torch device (default: CUDA when present)")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    cid = nerf_sim_scene.build_scene()
    k = CameraIntrinsics(640, 480, 450.0, 450.0, 320.0, 240.0)
    train = nerf_sim_scene.capture(cid, nerf_sim_scene.ring_poses(30), k)
    held = nerf_sim_scene.capture(cid, nerf_sim_scene.ring_poses(5, phase=0.5 + 1e-3), k)
    ks = k.scaled(0.5)
    held_gt = [cv2.resize(im, (ks.width, ks.height), interpolation=cv2.INTER_AREA) for im in held.images]
    views = [
        orthographic_view(0.0, 0.0),
        orthographic_view(np.deg2rad(20), np.deg2rad(-30)),
        orthographic_view(np.deg2rad(-30), np.deg2rad(20)),
    ]
    gt_rgb, gt_depth, gt_seg = nerf_sim_scene.render_views(cid, views)
    gt_hit = gt_depth < np.array([v.far_m for v in views])[:, None, None] - 1e-4
    table_id = 0  # the first body built
    obj = gt_hit & (gt_seg > table_id)
    # "Workspace": ground-truth surface points inside the field's box (the table reaches beyond it).
    box = FitConfig().field.box
    in_box = np.zeros_like(gt_hit)
    for i, v in enumerate(views):
        h, w = gt_depth[i].shape
        uu, vv = np.meshgrid(np.arange(w), np.arange(h))
        R, t = v.T_base_view[:3, :3], v.T_base_view[:3, 3]
        local = np.stack([(uu - v.cx) * v.pixel_size_m, (vv - v.cy) * v.pixel_size_m, gt_depth[i]], -1)
        pts = local @ R.T + t
        in_box[i] = np.all((pts > np.array(box.lo) + 1e-3) & (pts < np.array(box.hi) - 1e-3), axis=-1)
    gt_hit &= in_box
    obj &= in_box

    rows, result = [], {}
    for budget in args.fit_seconds:
        cfg = FitConfig(time_budget_s=budget, device=args.device)
        scene, stats = fit_scene(train, cfg)
        hr = scene.render_perspective(held.T_base_camera, ks)
        held_psnr = float(np.mean([psnr_db(a, b) for a, b in zip(hr.rgb_uint8(), held_gt)]))
        row = {
            "fit_s": stats.elapsed_s,
            "iterations": stats.iterations,
            "heldout_psnr_db": held_psnr,
            "train_psnr_db": stats.final_psnr_db,
            "occupancy": stats.occupancy_fraction,
            "samples_per_s": stats.samples_per_s,
        }
        for est in ("median", "expected") if args.depth == "both" else (args.depth,):
            r = scene.render_orthographic(views, depth=est)
            if est == "median" or args.depth == "expected":
                row["ortho_psnr_db"] = float(np.mean([psnr_db(a, b) for a, b in zip(r.rgb_uint8(), gt_rgb)]))
                row["ortho_topdown_psnr_db"] = psnr_db(r.rgb_uint8()[0], gt_rgb[0])
            err = np.abs(r.depth_m - gt_depth) * 1000.0
            both = gt_hit & r.mask
            e_all, e_obj = err[both], err[obj & r.mask]
            tag = "" if est == "median" else "_expected"
            row[f"depth_median_mm{tag}"] = float(np.median(e_all))
            row[f"depth_p90_mm{tag}"] = float(np.percentile(e_all, 90))
            row[f"object_depth_median_mm{tag}"] = float(np.median(e_obj)) if e_obj.size else float("nan")
            row[f"object_depth_p90_mm{tag}"] = float(np.percentile(e_obj, 90)) if e_obj.size else float("nan")
            row[f"hit_fraction{tag}"] = float((gt_hit & r.mask).sum() / max(gt_hit.sum(), 1))
        rows.append(row)
        result = row
        last_scene = scene

    print(
        f"{'fit s':>6} {'iters':>6} {'held dB':>8} {'ortho dB':>8} {'depth med/p90 mm':>17} "
        f"{'object med/p90 mm':>18} {'exp. obj med mm':>15} {'occ':>5}"
    )
    for r in rows:
        print(
            f"{r['fit_s']:6.1f} {r['iterations']:6d} {r['heldout_psnr_db']:8.2f} {r['ortho_psnr_db']:8.2f} "
            f"{r['depth_median_mm']:8.2f}/{r['depth_p90_mm']:7.2f} "
            f"{r['object_depth_median_mm']:9.2f}/{r['object_depth_p90_mm']:7.2f} "
            f"{r.get('object_depth_median_mm_expected', float('nan')):15.2f} {r['occupancy']:5.3f}"
        )

    render_s = float("nan")
    if not args.no_render_bench:
        grid = view_grid(11)
        last_scene._baked = None  # time the bake of the dense render grids too
        t0 = time.perf_counter()
        out = last_scene.render_orthographic(grid)
        render_s = time.perf_counter() - t0
        print(
            f"121 orthographic views {grid[0].height}x{grid[0].width} with depth: {render_s:.1f} s "
            f"({out.mask.mean():.2f} of pixels hit)"
        )
    result["render_121_s"] = render_s
    result["load_avg"] = os.getloadavg()[0]
    result["machine"] = (
        f"{platform.platform()} {platform.processor() or platform.machine()} cpus={os.cpu_count()} "
        f"torch_threads={torch.get_num_threads()} device={stats.device}"
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
