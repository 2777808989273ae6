"""Render a dataset's episodes again from the capture sets they keep, with a new NeRF fit.

    ros2 run mira_policy rerender_demos --data data/demos/bi-it100 --out data/demos/bi-it200 --fit-iterations 200

Each episode keeps the images the NeRF was fitted to (``mira_policy.episodes``), so a longer fit
(or a better NeRF) can replace its renders without the sim cell: the same views, labels, oracle
poses and capture set, new RGB and depth. Runs in-process (no ROS graph), one episode at a time,
written atomically under ``--out``; episodes already there are skipped, so an interrupted run resumes.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from mira_common.camera import CameraIntrinsics
from mira_common.fit_budget import FitBudget
from mira_common.views import View
from mira_perception.nerf import FitConfig, Scene, SceneRender, fit_scene
from mira_policy.episodes import (
    StoredEpisode,
    complete_episode_dirs,
    load_episode,
    remove_stale_temporaries,
    surface_offset_m,
    write_episode,
)


def fit_config(budget: FitBudget, seed: int = 0, device: str | None = None) -> FitConfig:
    """The FitConfig the NeRF node would use for ``budget`` (``nerf_node``: the same defaults)."""
    if not (budget.seconds or budget.iterations):
        raise ValueError("give a fit budget: seconds or iterations")
    fields = budget.goal_fields()
    return FitConfig(
        device=device,
        time_budget_s=float(fields["time_budget_s"]),
        max_iterations=int(fields["max_iterations"]) or FitConfig().max_iterations,
        seed=seed,
    )


def render_views(scene: Scene, views: Sequence[View], depth: str = "median") -> SceneRender:
    """Render views sharing one projection and size, as the NeRF node renders a request of them."""
    kinds = {view.projection for view in views}
    if len(kinds) != 1:
        raise ValueError(f"views must share one projection, got {sorted(kinds)}")
    if kinds == {"orthographic"}:
        return scene.render_orthographic(list(views), depth=depth)
    first = views[0]
    intrinsics = CameraIntrinsics(first.width, first.height, first.fx, first.fx, first.cx, first.cy)
    poses = np.stack([view.T_base_view for view in views])
    return scene.render_perspective(poses, intrinsics, first.near_m, first.far_m, depth=depth)


def rerender_episode(episode: StoredEpisode, config: FitConfig, depth: str = "median") -> StoredEpisode:
    """``episode`` with its views rendered from a new fit to its capture set; ``info`` records the fit
    and keeps the old ``info`` under ``rendered_before``."""
    if episode.capture is None:
        raise ValueError(f"episode of seed {episode.seed} keeps no capture set to fit")
    t = time.monotonic()
    scene, stats = fit_scene(episode.capture, config)
    fit_s, t = time.monotonic() - t, time.monotonic()
    render = render_views(scene, episode.views, depth)
    rgb, depth_m = render.rgb_uint8(), render.depth_m.astype(np.float32)
    info = {
        "fit_message": f"refit in-process: {stats.iterations} iterations in {stats.elapsed_s:.1f} s, "
        f"training PSNR {stats.final_psnr_db:.1f} dB on {stats.device}",
        "fit_psnr_db": stats.final_psnr_db,
        "fit_iterations": stats.iterations,
        "fit_seed": config.seed,
        "capture_views": len(episode.capture.images),
        "label_depth_error_mm": {
            "pick": 1e3 * surface_offset_m(depth_m, episode.pick, "pick"),
            "place": 1e3 * surface_offset_m(depth_m, episode.place, "place"),
        },
        "times_s": {"fit_s": round(fit_s, 2), "render_s": round(time.monotonic() - t, 2)},
        "rendered_before": episode.info,
    }
    return replace(episode, rgb=rgb, depth_m=depth_m, info=info)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="rerender_demos", description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="dataset whose episodes keep their capture sets")
    parser.add_argument("--out", type=Path, required=True, help="new dataset directory (not --data)")
    parser.add_argument("--fit-seconds", type=float, default=0.0, help="NeRF fit budget in seconds")
    parser.add_argument("--fit-iterations", type=int, default=0, help="fit this many iterations (machine-independent)")
    parser.add_argument("--fit-seed", type=int, default=0, help="the fit's seed (the NeRF node's is 0)")
    parser.add_argument("--depth", default="median", choices=("median", "expected"), help="depth estimator")
    parser.add_argument("--device", default=None, help="cpu | cuda (default: CUDA when present)")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        config = fit_config(FitBudget(args.fit_seconds, args.fit_iterations), args.fit_seed, args.device)
    except ValueError as exc:
        parser.error(str(exc))
    if args.out.resolve() == args.data.resolve():
        parser.error("--out must differ from --data: the episodes there are the ones being rendered again")
    sources = complete_episode_dirs(args.data)
    if not sources:
        print(f"rerender_demos: no episodes in {args.data}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    for stale in remove_stale_temporaries(args.out):
        print(f"removed half-written {stale.name}", flush=True)
    done = {p.name for p in complete_episode_dirs(args.out)}
    todo = [p for p in sources if p.name not in done]  # an episode keeps its name: seeded or taught
    if done:
        print(f"{len(done)} episodes already in {args.out}; resuming", flush=True)
    t_start, failed = time.monotonic(), 0
    for i, path in enumerate(todo, 1):
        try:
            episode = load_episode(path, with_capture=True)
            episode = rerender_episode(episode, config, args.depth)
        except (ValueError, OSError) as exc:  # one bad episode does not stop the others
            failed += 1
            print(f"{path.name}: not rendered - {exc}", flush=True)
            continue
        write_episode(args.out, episode, name=path.name)
        err, before = episode.info["label_depth_error_mm"], episode.info["rendered_before"]
        print(
            f"[{i}/{len(todo)}] {path.name}: {episode.info['fit_iterations']} iterations "
            f"(before {before.get('fit_iterations', '?')}), PSNR {episode.info['fit_psnr_db']:.1f} dB "
            f"(before {before.get('fit_psnr_db', float('nan')):.1f}); depth at labels - tip: pick {err['pick']:.1f} mm, "
            f"place {err['place']:.1f} mm; {episode.info['times_s']}, total {time.monotonic() - t_start:.0f} s",
            flush=True,
        )
    total = len(complete_episode_dirs(args.out))
    print(f"rerender_demos: {total}/{len(sources)} episodes in {args.out}", flush=True)
    return 0 if not failed else 1


if __name__ == "__main__":
    sys.exit(main())
