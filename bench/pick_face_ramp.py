"""What the pick network's depth channel shows of the demonstrated pick face, per dataset.

Run: ``. ./env.sh && python bench/pick_face_ramp.py --data DIR [DIR ...] [--checkpoint PATH]``.
For each stored episode it takes the demonstrated pick view (aligned with the face the oracle picks,
so the face is seen square on) and reads, at the labelled pixel, the inputs the checkpoint's
networks get (``mira_policy.inputs.view_inputs`` with its ``InputConfig``): the depth channel's
gradient (m/m, mean over a 7 x 7 pixel window), the depth channel itself (m) and the slope channel.
For a checkpoint whose pick reads the relief instead (``--pick-relief``) it is that channel, in m.

Why: with table-relative depth the depth channel is the distance along each ray to the table
plane, so a face seen square on ramps across it (by tan of the face's tilt from the table, plus
what the window catches of the face's edges) and reads further from the table the steeper the
view. A network trained on parts tilted <= 30 deg (faces <= 41 deg) sees only those faces'
readings; out of distribution the top face is tilted 42-60 deg and reads beyond them, while a side
face, then tilted 30-48 deg from the table, would read closer to the trained range (not measured here). Comparing a training set with an out-of-distribution
validation set shows whether the input itself carries the tilt. Ends with one JSON line of the
medians per dataset (and the machine).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from bench_common import machine

from mira_policy.checkpoints import load_agent, shipped_checkpoint
from mira_policy.episodes import EpisodeDirectory, load_episode
from mira_policy.inputs import InputConfig, view_inputs

WINDOW_PX = 7


def face_reading(ep, config: InputConfig) -> dict[str, float]:
    """The ramp and value of the depth channel the pick reads (depth or relief) and the slope at the
    demonstrated pick pixel."""
    i = ep.pick.view_index
    view = ep.views[i]
    x = view_inputs(ep.rgb[i : i + 1].astype(np.float32) / 255.0, ep.depth_m[i : i + 1], [view], config)[0]
    scale_m = config.relief_scale_m if config.pick_relief else config.depth_scale_m
    depth_m = x[config.pick_channels[3]].numpy() * scale_m  # the depth's place: depth, or relief
    u, v = round(ep.pick.u), round(ep.pick.v)
    half = WINDOW_PX // 2
    window = depth_m[max(v - half, 0) : v + half + 1, max(u - half, 0) : u + half + 1]
    grad_v, grad_u = np.gradient(window, view.pixel_size_m)
    return {
        "view_tilt_deg": float(np.degrees(np.arccos(np.clip(-view.direction[2], -1.0, 1.0)))),
        "ramp": float(np.hypot(grad_u, grad_v).mean()),
        "depth_m": float(depth_m[v, u]),
        "slope": float(x[4, v, u]) if config.slope_channel else float("nan"),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, nargs="+", required=True, help="episode directories to compare")
    parser.add_argument("--checkpoint", type=Path, default=shipped_checkpoint("block-insertion", 10))
    args = parser.parse_args()
    torch.set_num_threads(min(2, torch.get_num_threads()))
    agent, _ = load_agent(args.checkpoint)
    config = agent.config.inputs
    summary: dict[str, dict] = {}
    print("| data | seed | pick view tilt deg | depth ramp m/m | depth m | slope |")
    print("|---|---|---|---|---|---|")
    for data in args.data:
        rows = []
        for path in EpisodeDirectory(data, agent.config.transport.n_rotations).paths:
            ep = load_episode(path)
            row = {"seed": ep.seed, **face_reading(ep, config)}
            rows.append(row)
            print(f"| {data.name} | {ep.seed} | {row['view_tilt_deg']:.0f} | {row['ramp']:.2f} | "
                  f"{row['depth_m']:.3f} | {row['slope']:.2f} |")  # fmt: skip
        if not rows:
            print(f"pick_face_ramp: no episodes in {data}", file=sys.stderr)
            return 1
        summary[data.name] = {
            "episodes": len(rows),
            **{f"median_{k}": round(float(np.median([r[k] for r in rows])), 3) for k in ("view_tilt_deg", "ramp", "depth_m", "slope")},
            "max_ramp": round(max(r["ramp"] for r in rows), 3),
        }  # fmt: skip
    print(
        json.dumps(
            {"bench": "pick_face_ramp", "checkpoint": str(args.checkpoint), "datasets": summary, "machine": machine()}
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
