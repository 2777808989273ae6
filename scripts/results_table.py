"""The README's results table, made from the shipped checkpoints' evaluation summaries
(``checkpoints/<model>/evaluation-<task>-<distribution>[-kit].json``, written by
``bench/evaluate.py``: the benchmark runner's, and the default cycle's, ``--runner kit``).

    python scripts/results_table.py            # print the table
    python scripts/results_table.py --check    # exit 1 when README.md's table is not this one
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The paper's success rates for 10 demonstrations (Table 1, simulated Ravens tasks), percent.
PAPER_PERCENT = {
    ("block-insertion", "in-distribution"): 84,
    ("block-insertion", "out-of-distribution"): 74,
}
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


def table(root: Path = ROOT) -> str:
    by_row: dict[tuple[str, str], dict[str, dict]] = {}
    for summary in summaries(root):
        key = (summary["task"], summary["distribution"])
        if key in PAPER_PERCENT and summary["demos"] == 10:
            by_row.setdefault(key, {})[summary.get("runner", "bench")] = summary
    if not by_row:
        raise SystemExit("no evaluation summaries beside the shipped checkpoints")

    def cell(summary: dict | None) -> str:
        if summary is None:
            return "-"
        return f"**{round(100 * summary['successes'] / summary['episodes'])} %**"  # counts live in results/

    rows = [
        f"| {ROW_LABELS[key[1]]} | {cell(runs.get('bench'))} | {cell(runs.get('kit'))} | {PAPER_PERCENT[key]} % |"
        for key, runs in sorted(by_row.items())
    ]
    header = "| block-insertion, 10 demonstrations | benchmark runner | the default cycle | paper |\n|---|---|---|---|"
    return header + "\n" + "\n".join(rows)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 when README.md's table differs")
    args = parser.parse_args()
    made = table()
    if args.check:
        if made not in (ROOT / "README.md").read_text():
            print("README.md's results table is not the one the summaries make:\n" + made, file=sys.stderr)
            return 1
        return 0
    print(made)
    return 0


if __name__ == "__main__":
    sys.exit(main())
