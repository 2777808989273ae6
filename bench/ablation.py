"""The paper's ablations, measured on the same held-out layouts: checkpoints trained by one recipe
that differ in one setting (multi-view negatives, projection), side by side.

Run: ``. ./env.sh && python bench/ablation.py [--checkpoints A B ...] [--data DIR]``. Each
checkpoint is measured as ``bench/policy_fit.py`` measures one (no ROS, no rendering: the stored
grid views of each episode stand in for the capture and fit, and the node's answer is executed in
the episode's scene rebuilt in pybullet); the default pair is ``data/checkpoints/ablation-*-800``
(trained by the commands in ``results/candidates/ablation-*-800/run.json``, or restored from git
history as ``results/README.md`` says) and the default data the validation set they were chosen on
(``collect_demos --split validation``: seeds never trained on). The run.json settings in which the
checkpoints differ are printed first, so a pair that differs in more than the ablated setting shows.

Episodes must share one projection with the checkpoint (a perspective checkpoint is measured on
perspective episodes): ``--data`` takes one directory per checkpoint, or one for all.
Ends with one JSON line: per checkpoint its settings, medians and counts (and the machine).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from bench_common import machine
from policy_fit import measure

from mira_policy.checkpoints import read_run_info, views_projection

REPO = Path(__file__).resolve().parent.parent
CANDIDATES = REPO / "data" / "checkpoints"
DEFAULT_CHECKPOINTS = [
    CANDIDATES / "ablation-full-800" / "last.pt",
    CANDIDATES / "ablation-no-multiview-800" / "last.pt",
]
DEFAULT_DATA = REPO / "data" / "demos" / "bi-it100-validation"
# run.json entries that describe a run's history or outcome, not its recipe
_NOT_SETTINGS = {
    "command",
    "status",
    "steps_done",
    "last_loss",
    "wall_s_last_run",
    "train_wall_s",
    "earlier_runs",
    "surface_offsets_m",
    "recipe_overrides",
    "assembled_from",
}


def one_decimal(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def settings(info: dict, prefix: str = "") -> dict:
    """A run's recipe as flat ``key.subkey`` entries (the agent's network sizes included)."""
    flat = {}
    for k, v in info.items():
        if k in _NOT_SETTINGS:
            continue
        if isinstance(v, dict):
            flat.update(settings(v, f"{prefix}{k}."))
        else:
            flat[prefix + k] = v
    return flat


def differing_settings(infos: list[dict]) -> dict[str, list]:
    flat = [settings(info) for info in infos]
    keys = sorted(set().union(*flat))
    return {k: [f.get(k) for f in flat] for k in keys if len({json.dumps(f.get(k)) for f in flat}) > 1}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoints", type=Path, nargs="+", default=DEFAULT_CHECKPOINTS)
    parser.add_argument(
        "--data", type=Path, nargs="+", default=[DEFAULT_DATA], help="one directory, or one per checkpoint"
    )
    parser.add_argument("--replay", action=argparse.BooleanOptionalAction, default=True)
    args = parser.parse_args()
    if len(args.data) not in (1, len(args.checkpoints)):
        parser.error("--data takes one directory or one per checkpoint")
    for path in [*args.checkpoints, *args.data]:
        if not path.exists():
            print(f"ablation: {path} does not exist", file=sys.stderr)
            return 1
    torch.set_num_threads(min(2, torch.get_num_threads()))
    data = args.data * len(args.checkpoints) if len(args.data) == 1 else args.data
    infos = [read_run_info(c) or {} for c in args.checkpoints]
    differs = differing_settings(infos)
    print("settings that differ:", ", ".join(f"{k} {v}" for k, v in differs.items()) or "none")
    results = []
    for checkpoint, info, episodes in zip(args.checkpoints, infos, data):
        print(f"\n{checkpoint} on {episodes}:")
        summary = measure(checkpoint, episodes, args.replay)
        if summary is None:
            return 1
        summary.pop("bench")
        results.append({
            **summary,
            "data": str(episodes),
            "multiview_negatives": info.get("recipe", info).get("multiview_negatives", True),
            "projection": views_projection(info),
        })  # fmt: skip
    print("\n| checkpoint | multi-view negatives | projection | step | pick axis deg | pick axis within 15 deg "
          "| pick mm | place yaw given the pick deg | replay picked | replay seated |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        n = r["episodes"]
        print(f"| {Path(r['checkpoint']).parent.name} | {r['multiview_negatives']} | {r['projection']} | {r['step']} | "
              f"{one_decimal(r['median_pick_axis_deg'])} | {r['pick_axis_within_15deg']}/{n} | {one_decimal(r['median_pick_mm'])} | "
              f"{one_decimal(r['median_given_pick_place_nearest_yaw_deg'])} | {r.get('replay_picked', '-')}/{n} | "
              f"{r.get('replay_successes', '-')}/{n} |")  # fmt: skip
    print(
        json.dumps({"bench": "ablation", "differing_settings": differs, "checkpoints": results, "machine": machine()})
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
