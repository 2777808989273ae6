"""How well the rendered depth shows the goal's orientation, the cue the place's view choice needs.

Run: ``. ./env.sh && python bench/place_geometry.py --data data/demos/bi-it200-validation``.
Per episode, in every grid view: the NeRF depth within ``--radius-m`` of the demonstrated place
point is unprojected to base_link and a plane fitted to it (least squares, SVD); its normal is
compared with the demonstrated place direction (the view the policy should choose). Also the
grid view nearest to the mean of those normals: a view chosen from the depth alone. A
geometry check of the renders, no model involved. Prints a table and ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from bench_common import machine

from mira_common.views import View
from mira_policy.episodes import StoredEpisode, complete_episode_dirs, load_episode


def axis_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two lines (sign ignored), degrees."""
    cos = abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(min(1.0, cos))))


def plane_normal(view: View, depth_m: np.ndarray, point_base: np.ndarray, radius_m: float) -> np.ndarray | None:
    """Unit normal (pointing against the view axis) of the plane through the rendered surface
    within ``radius_m`` of ``point_base``'s pixel; None with fewer than 10 surface pixels there."""
    u0, v0, _ = view.point_to_pixel(point_base)
    vv, uu = np.mgrid[0 : depth_m.shape[0], 0 : depth_m.shape[1]]
    near = ((uu - u0) ** 2 + (vv - v0) ** 2 <= (radius_m / view.pixel_size_m) ** 2) & np.isfinite(depth_m)
    if near.sum() < 10:
        return None
    points = view.pixel_to_point(uu[near], vv[near], depth_m[near])
    normal = np.linalg.svd(points - points.mean(0), full_matrices=False)[2][-1]
    return -normal if normal @ view.direction > 0 else normal


def episode_geometry(episode: StoredEpisode, radius_m: float) -> dict:
    place_view = episode.views[episode.place.view_index]
    place_dir = place_view.direction
    point = place_view.pixel_to_point(episode.place.u, episode.place.v, episode.place.depth_m)
    grid = [i for i, role in enumerate(episode.roles) if role == "negative"]
    normals = [plane_normal(episode.views[i], episode.depth_m[i], point, radius_m) for i in grid]
    seen = [(i, n) for i, n in zip(grid, normals) if n is not None]
    errors = [axis_angle_deg(n, place_dir) for _, n in seen]
    mean_normal = np.mean([n for _, n in seen], axis=0)
    chosen = min(grid, key=lambda i: axis_angle_deg(episode.views[i].direction, mean_normal))
    return {
        "seed": episode.seed,
        "fit_iterations": episode.info.get("fit_iterations"),
        "views": len(seen),
        "normal_error_deg": float(np.median(errors)),
        "mean_normal_error_deg": axis_angle_deg(mean_normal, place_dir),
        "view_from_normal_deg": axis_angle_deg(episode.views[chosen].direction, place_dir),
        "nearest_grid_view_deg": min(axis_angle_deg(episode.views[i].direction, place_dir) for i in grid),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="episodes with grid views (collect_demos)")
    parser.add_argument("--radius-m", type=float, default=0.035, help="surface around the place point (the slot)")
    args = parser.parse_args(argv)
    paths = complete_episode_dirs(args.data)
    if not paths:
        raise SystemExit(f"place_geometry: no episodes in {args.data}")
    rows = [episode_geometry(load_episode(p), args.radius_m) for p in paths]
    print(f"{args.data}: plane fits within {args.radius_m * 1e3:.0f} mm of the demonstrated place point")
    print(
        "| seed | fit iterations | grid views | normal error, median deg | mean normal deg | view from it deg | nearest grid view deg |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['seed']} | {r['fit_iterations']} | {r['views']} | {r['normal_error_deg']:.1f} | "
            f"{r['mean_normal_error_deg']:.1f} | {r['view_from_normal_deg']:.1f} | {r['nearest_grid_view_deg']:.1f} |"
        )
    result = {
        "bench": "place_geometry",
        "data": str(args.data),
        "episodes": len(rows),
        "radius_m": args.radius_m,
        "median_fit_iterations": float(np.median([r["fit_iterations"] or np.nan for r in rows])),
        "median_normal_error_deg": round(float(np.median([r["normal_error_deg"] for r in rows])), 2),
        "median_view_from_normal_deg": round(float(np.median([r["view_from_normal_deg"] for r in rows])), 2),
        "view_from_normal_within_10deg": sum(r["view_from_normal_deg"] <= 10.0 for r in rows),
        "seeds": [r["seed"] for r in rows],
        "machine": machine(),
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
