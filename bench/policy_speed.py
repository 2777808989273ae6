"""Times MIRA pick + place inference over the view grid (rendering excluded), shipped network sizes.

Run: ``. ./env.sh && nice -n 10 python bench/policy_speed.py``. Prints a stage table and ends with one
JSON line (views, pick_s, place_s, ..., machine). Inputs are random images over a flat table depth,
which costs the same as real renderings: no stage depends on the image content. ``--checkpoint
PATH`` times that checkpoint's networks as they are (sizes, inputs, pick ensemble: the shipped
one is ``checkpoints/block-insertion-10demos/last.pt``) instead of the size options.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from mira_common.views import view_grid
from mira_policy.agent import AgentConfig, MiraAgent
from mira_policy.checkpoints import checkpoint_digest, load_agent
from mira_policy.inputs import view_inputs


def _loadavg() -> str:
    try:
        with open("/proc/loadavg") as f:
            return f.read().strip()
    except OSError:
        return "n/a"


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--grid-k", type=int, default=11, help="views = k * k (11: the paper's 121)")
    parser.add_argument(
        "--fine-pairs", type=int, default=AgentConfig().fine_pairs, help="full-resolution (view, rotation) pairs"
    )
    parser.add_argument(
        "--coarse-networks",
        action="store_true",
        help="the coarse place pass with networks of its own (train --coarse-networks)",
    )
    parser.add_argument(
        "--place-rotations",
        type=int,
        default=AgentConfig().transport.n_rotations,
        help="place rotations searched (bench/policy_fit.py --place-rotations: more need no retraining)",
    )
    parser.add_argument(
        "--pick-ensemble", type=int, default=1, help="pick networks averaged (mira_policy.assemble; 1: the paper's)"
    )
    parser.add_argument(
        "--checkpoint", type=Path, default=None, help="time this checkpoint's networks (the size options are ignored)"
    )
    parser.add_argument("--repeats", type=int, default=2, help="timed runs; the fastest is reported")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    args = parser.parse_args(argv)

    torch.manual_seed(0)
    views = view_grid(k=args.grid_k)
    n, h, w = len(views), views[0].height, views[0].width
    rng = np.random.default_rng(0)
    rgb = rng.random((n, h, w, 3), dtype=np.float32)
    depth = np.stack([np.full((h, w), v.point_to_pixel(np.array([0.5, 0.0, 0.0]))[2], np.float32) for v in views])
    if args.checkpoint is not None:
        agent, _ = load_agent(args.checkpoint, args.device)
    else:
        base = AgentConfig()
        transport = dataclasses.replace(
            base.transport, coarse_networks=args.coarse_networks, n_rotations=args.place_rotations
        )
        config = AgentConfig(transport=transport, fine_pairs=args.fine_pairs, pick_ensemble=args.pick_ensemble)
        agent = MiraAgent(config).to(args.device)
    load_before = _loadavg()
    agent.act(rgb[:11], depth[:11], views[:11])  # warm-up: allocator, kernels
    best: dict[str, float] | None = None
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        x = view_inputs(rgb, depth, views, agent.config.inputs)
        t_inputs = time.perf_counter() - t0
        action = agent.act_on_inputs(x, depth, views)
        timings = {"inputs": t_inputs, **action.timings_s}
        if best is None or sum(timings.values()) < sum(best.values()):
            best = timings
    assert best is not None
    params = agent.parameter_counts()
    cfg = agent.config
    tcfg = cfg.transport
    pick_s = best["pick_fcn_argmax"]
    place_s = sum(v for k, v in best.items() if k.startswith("place_"))
    fine_searched = (
        f"{tcfg.n_rotations} rotations of {cfg.fine_views} view(s)"
        if tcfg.coarse_networks
        else f"{cfg.fine_pairs} pairs"
    )
    rows = [
        ("view inputs (normalise RGB-D)", best["inputs"], "-"),
        (
            f"pick FCN{f' x{cfg.pick_ensemble}' * (cfg.pick_ensemble > 1)} w{cfg.pick.fcn.base_width} "
            f"L{cfg.pick.fcn.levels} + argmax, {n} views",
            pick_s,
            params["pick"],
        ),
        (
            f"place query FCN{'s' * tcfg.coarse_networks} (pick view) + 2x{tcfg.n_rotations} rotated crops",
            best["place_query_kernels"],
            params["transport_query"] + params.get("transport_coarse_query", 0),
        ),
        (
            f"place key FCN{'s' * tcfg.coarse_networks} w{tcfg.fcn.base_width} L{tcfg.fcn.levels}"
            f" -> {tcfg.fcn.out_channels} ch, "
            + (f"coarse {n} views, fine {cfg.fine_views}" if tcfg.coarse_networks else f"{n} views"),
            best["place_key_fcn"],
            params["transport_key"] + params.get("transport_coarse_key", 0),
        ),
        (
            f"place coarse FFT search 1/{tcfg.coarse_factor} res, {n} x {tcfg.n_rotations}",
            best["place_search_coarse"],
            "-",
        ),
        (
            f"place fine FFT search full res, {fine_searched}",
            best["place_search_fine"],
            "-",
        ),
    ]
    print(f"{'stage':<60} {'time_s':>8} {'params':>9}")
    for name, t, p in rows:
        print(f"{name:<60} {t:>8.3f} {p!s:>9}")
    print(f"{'total pick + place (excl. inputs)':<60} {pick_s + place_s:>8.3f} {sum(params.values()):>9}")
    result = {
        "views": n,
        "height": h,
        "width": w,
        "pick_s": round(pick_s, 3),
        "place_s": round(place_s, 3),
        "inputs_s": round(best["inputs"], 3),
        "total_s": round(pick_s + place_s, 3),
        "stages_s": {k: round(v, 3) for k, v in best.items()},
        "parameters": params,
        "n_rotations": tcfg.n_rotations,
        "crop_px": 2 * tcfg.crop_radius_px + 1,
        "fine_pairs": cfg.fine_pairs,
        "pick_ensemble": cfg.pick_ensemble,
        "coarse_networks": tcfg.coarse_networks,
        "fine_views": cfg.fine_views if tcfg.coarse_networks else 0,
        "checkpoint": str(args.checkpoint) if args.checkpoint else None,
        "checkpoint_sha256": checkpoint_digest(args.checkpoint.read_bytes()) if args.checkpoint else None,
        "device": args.device,
        "machine": {
            "node": platform.node(),
            "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "loadavg_before": load_before,
            "loadavg_after": _loadavg(),
        },
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
