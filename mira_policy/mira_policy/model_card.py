"""``MODEL_CARD.md`` of a trained checkpoint, written from its records: ``run.json`` (data, recipe,
command, training time) and the evaluation summaries ``bench/evaluate.py`` writes beside it
(scores with their seeds and fit settings, failures by reason). Nothing in it is typed by hand,
so running it again after an evaluation brings the card up to date.
"""

from __future__ import annotations

import json
from pathlib import Path

from mira_common.atomic_file import atomic_write
from mira_policy.checkpoints import RUN_INFO_NAME, checkpoint_digest
from mira_policy.training import CHECKPOINT_NAME

CARD_NAME = "MODEL_CARD.md"
DISTRIBUTIONS = ("in-distribution", "out-of-distribution")


def evaluation_summaries(checkpoint_dir: Path, task: str, sha256: str) -> list[dict]:
    """The evaluation summaries beside the checkpoint that score these weights, in a stable order."""
    found = []
    for path in sorted(checkpoint_dir.glob(f"evaluation-{task}-*.json")):
        summary = json.loads(path.read_text())
        if summary.get("checkpoint_sha256") == sha256 and summary.get("bench") == "evaluate":
            found.append({**summary, "file": path.name})
    return found


def _fit_setting(summary: dict) -> str:
    if summary.get("fit_iterations"):
        return f"{summary['fit_iterations']}-iteration fits"
    if summary.get("fit_seconds"):
        return f"{summary['fit_seconds']:g} s fits"
    return "the cell's default fits"


def _sources(info: dict) -> str:
    """Where the demonstrations came from: the seeds of the collected ones, the count of taught ones."""
    seeds = info.get("episode_seeds", [])
    taught = sum(1 for name in info.get("episode_names", []) if name.startswith("taught_"))
    parts = [f"seeds {_seeds(seeds)} (sim oracle)"] if seeds else []
    if taught:
        parts.append(f"{taught} taught by an operator")
    return " and ".join(parts) or "none named"


def _seeds(seeds: list[int]) -> str:
    if len(seeds) > 4 and seeds == list(range(seeds[0], seeds[-1] + 1, 2)):
        return f"odd {seeds[0]}-{seeds[-1]}" if seeds[0] % 2 else f"even {seeds[0]}-{seeds[-1]}"
    return ", ".join(str(s) for s in seeds)


def model_card(checkpoint_dir: Path | str) -> str:
    """The card's Markdown for the checkpoint in ``checkpoint_dir`` (its last.pt and run.json)."""
    checkpoint_dir = Path(checkpoint_dir)
    info = json.loads((checkpoint_dir / RUN_INFO_NAME).read_text())
    sha = checkpoint_digest((checkpoint_dir / CHECKPOINT_NAME).read_bytes())
    task = info.get("task", "unknown task")
    recipe = info.get("recipe", {})
    overrides = info.get("recipe_overrides", {})
    fits = info.get("demonstration_fits", {})
    lines = [
        f"# {task}, {info.get('episodes', '?')} demonstrations",
        "",
        "Written by `ros2 run mira_policy make_model` from this directory's records (`run.json` and the",
        "evaluation summaries beside it); run it again to bring the card up to date.",
        "",
        f"- **File:** `{CHECKPOINT_NAME}`, SHA-256 prefix **{sha}** (the evaluation summaries' `checkpoint_sha256`).",
        f"- **Networks:** {recipe.get('pick_ensemble', 1)} pick network(s) and one Transport over "
        f"{info.get('projection', 'orthographic')} views (`run.json`, `agent_config`).",
        "",
        "## Data",
        "",
        f"{info.get('episodes', '?')} demonstrations of {task} in `{info.get('data', '?')}`: "
        + _sources(info)
        + (
            f", NeRF fits of {fits['iterations_median']} iterations (median PSNR {fits['psnr_db_median']:.1f} dB)."
            if fits
            else "."
        ),
        "",
        "## Recipe",
        "",
        f"`{info.get('recipe_name', '?')}`"
        + (f" with {', '.join(f'`{k}={v}`' for k, v in overrides.items())}" if overrides else "")
        + " (every field in `run.json`, `recipe`):",
        "",
        f"    {info.get('command', '?')}",
        "",
        f"Training: {info.get('train_wall_s', 0.0) / 60:.0f} min on {info.get('device', '?')}.",
        "",
        "## Scores",
        "",
    ]
    summaries = evaluation_summaries(checkpoint_dir, task, sha)
    if summaries:
        lines += [
            "Every stage through the simulated graph, scored by the task's own verdict (`bench/evaluate.py`):",
            "",
            "| distribution | seated | test seeds | fits | runner | record |",
            "|---|---|---|---|---|---|",
        ]
        for s in summaries:
            rate = f"{s['successes']}/{s['episodes']} ({100 * s['success_rate']:.0f} %)"
            lines.append(
                f"| {s['distribution']} | {rate} | {_seeds(s.get('seeds', []))} | {_fit_setting(s)} | "
                f"{s.get('runner', 'bench')} | `{s['file']}` |"
            )
        failures: dict[str, int] = {}
        for s in summaries:
            for reason, count in (s.get("failures_by_reason") or {}).items():
                failures[reason] = failures.get(reason, 0) + count
        lines += ["", "## Known failure modes", ""]
        if failures:
            lines += [
                f"- `{reason}`: {count} episode(s)" for reason, count in sorted(failures.items(), key=lambda x: -x[1])
            ]
        else:
            lines.append("None recorded by reason in these evaluations.")
    else:
        lines += ["Not scored yet. On fresh test seeds, for each distribution:", ""]
        lines += [
            f"    python bench/evaluate.py --task {task} --distribution {d} --demos {info.get('episodes', 10)} "
            f"--episodes 50 --seed-offset 100 --checkpoint {checkpoint_dir / CHECKPOINT_NAME}"
            for d in DISTRIBUTIONS
        ]
    return "\n".join(lines) + "\n"


def write_model_card(checkpoint_dir: Path | str) -> Path:
    path = Path(checkpoint_dir) / CARD_NAME
    with atomic_write(path, "w") as f:
        f.write(model_card(checkpoint_dir))
    return path
