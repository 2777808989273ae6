"""The README's results table, made from the shipped checkpoints' evaluation summaries
(``checkpoints/<model>/evaluation-<task>-<distribution>.json``, written by ``bench/evaluate.py``).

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
    rows = []
    for summary in summaries(root):
        key = (summary["task"], summary["distribution"])
        if key not in PAPER_PERCENT or summary["demos"] != 10:
            continue
        rate = round(100 * summary["successes"] / summary["episodes"])
        rows.append(f"| {ROW_LABELS[summary['distribution']]} | **{rate} %** | {PAPER_PERCENT[key]} % |")
    if not rows:
        raise SystemExit("no evaluation summaries beside the shipped checkpoints")
    header = "| block-insertion, 10 demonstrations | shipped checkpoint | paper |\n|---|---|---|"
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
