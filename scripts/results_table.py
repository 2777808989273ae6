"""The README's results table and a bar chart against the paper, made from the shipped
checkpoints' evaluation summaries (``checkpoints/<model>/evaluation-<task>-<distribution>[-kit].json``,
written by ``bench/evaluate.py``: the benchmark runner's, and the default cycle's, ``--runner kit``).

    python scripts/results_table.py                                 # print the table
    python scripts/results_table.py --check                         # exit 1 when README.md's table is not this one
    python scripts/results_table.py --chart docs/images/results.png # also draw the chart
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# The paper's success rates for 10 demonstrations (Table 1, simulated Ravens tasks), percent.
PAPER_PERCENT = {
    ("block-insertion", "in-distribution"): 84,
    ("block-insertion", "out-of-distribution"): 74,
    ("place-red-in-green", "in-distribution"): 89,
    ("place-red-in-green", "out-of-distribution"): 56,
    ("hanging-disks", "in-distribution"): 68,
    ("hanging-disks", "out-of-distribution"): 43,
    ("stacking-objects", "in-distribution"): 21,
    ("stacking-objects", "out-of-distribution"): 3,
}
RUNNERS = (("bench", "benchmark runner"), ("kit", "the default cycle"))
ROW_LABELS = {
    "in-distribution": "in distribution (parts tilted up to 30 deg)",
    "out-of-distribution": "out of distribution (tilted 30-45 deg)",
}


def summaries(root: Path = ROOT) -> list[dict]:
    found = []
    for path in sorted((root / "checkpoints").glob("*/evaluation-*.json")):
        summary = json.loads(path.read_text())
        if summary.get("bench") == "evaluate":
            found.append(summary)
    return found


def scores(root: Path = ROOT) -> dict[tuple[str, str], dict[str, dict]]:
    """(task, distribution) -> runner -> the summary of the shipped 10-demonstration model."""
    by_row: dict[tuple[str, str], dict[str, dict]] = {}
    for summary in summaries(root):
        key = (summary["task"], summary["distribution"])
        if key in PAPER_PERCENT and summary["demos"] == 10:
            by_row.setdefault(key, {})[summary.get("runner", "bench")] = summary
    if not by_row:
        raise SystemExit("no evaluation summaries beside the shipped checkpoints")
    return by_row


def percent(summary: dict) -> int:
    return round(100 * summary["successes"] / summary["episodes"])


def table(root: Path = ROOT) -> str:
    by_row = scores(root)

    def cell(summary: dict | None) -> str:
        if summary is None:
            return "-"
        return f"**{percent(summary)} %**"  # counts live in results/

    rows = [
        f"| {ROW_LABELS[key[1]]} | {cell(runs.get('bench'))} | {cell(runs.get('kit'))} | {PAPER_PERCENT[key]} % |"
        for key, runs in sorted(by_row.items())
    ]
    header = "| block-insertion, 10 demonstrations | benchmark runner | the default cycle | paper |\n|---|---|---|---|"
    return header + "\n" + "\n".join(rows)


def chart(root: Path = ROOT) -> np.ndarray:
    """A grouped bar chart (BGR image): per task and distribution, each runner's success rate
    beside the paper's."""
    by_row = scores(root)
    colours = {"bench": (180, 120, 40), "kit": (60, 160, 60), "paper": (170, 170, 170)}  # BGR
    groups = sorted(by_row.items())
    bar_w, gap, left, top, height = 34, 40, 60, 40, 300
    width = max(620, left + len(groups) * (3 * bar_w + gap) + 20)  # room for the title and legend
    image = np.full((top + height + 110, width, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for p in range(0, 101, 20):  # the axis in percent
        y = top + height - round(height * p / 100)
        cv2.line(image, (left - 5, y), (width - 10, y), (225, 225, 225), 1)
        cv2.putText(image, f"{p}%", (8, y + 5), font, 0.45, (90, 90, 90), 1, cv2.LINE_AA)
    for g, ((task, distribution), runs) in enumerate(groups):
        x0 = left + g * (3 * bar_w + gap)
        values = [(name, percent(runs[name])) for name, _ in RUNNERS if name in runs]
        values.append(("paper", PAPER_PERCENT[(task, distribution)]))
        for b, (name, value) in enumerate(values):
            x, y = x0 + b * bar_w, top + height - round(height * value / 100)
            cv2.rectangle(image, (x, y), (x + bar_w - 4, top + height), colours[name], -1)
            cv2.putText(image, str(value), (x + 2, y - 6), font, 0.42, (40, 40, 40), 1, cv2.LINE_AA)
        for line, text in enumerate((task, distribution.replace("-distribution", " distr."))):
            cv2.putText(image, text, (x0, top + height + 20 + 16 * line), font, 0.42, (40, 40, 40), 1, cv2.LINE_AA)
    legend = [(label, colours[name]) for name, label in RUNNERS] + [("paper, 10 demonstrations", colours["paper"])]
    for i, (label, colour) in enumerate(legend):
        y = top + height + 68 + 16 * (i % 2)
        x = left + 230 * (i // 2)
        cv2.rectangle(image, (x, y - 10), (x + 12, y + 2), colour, -1)
        cv2.putText(image, label, (x + 18, y), font, 0.45, (40, 40, 40), 1, cv2.LINE_AA)
    cv2.putText(image, "success rate, shipped models (test seeds; records in results/)", (left, 24), font, 0.5,
                (40, 40, 40), 1, cv2.LINE_AA)  # fmt: skip
    return image


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 when README.md's table differs")
    parser.add_argument("--chart", type=Path, default=None, help="also draw the bar chart to this PNG")
    args = parser.parse_args()
    made = table()
    if args.chart is not None:
        args.chart.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(args.chart), chart()):
            print(f"results_table: could not write {args.chart}", file=sys.stderr)
            return 1
    if args.check:
        if made not in (ROOT / "README.md").read_text():
            print("README.md's results table is not the one the summaries make:\n" + made, file=sys.stderr)
            return 1
        return 0
    print(made)
    return 0


if __name__ == "__main__":
    sys.exit(main())
