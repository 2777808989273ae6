"""bench/evaluate.py (its records: bench/graph_evaluation.py) resumes only the episodes of the same weights, slot and NeRF fit budget."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from bench_modules import bench_module

from mira_common.fit_budget import FitBudget


@pytest.fixture(scope="module")
def evaluate():
    with bench_module("graph_evaluation") as module:
        yield module


def write_records(path: Path, records: list[dict]) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in records))


def test_a_results_file_resumes_only_episodes_of_the_same_fit_budget(evaluate, tmp_path):
    base = {"task": "block-insertion", "checkpoint_sha256": "abc", "slot_clearance_mm": 9.0, "success": True}
    results = tmp_path / "episodes.jsonl"
    write_records(
        results,
        [
            {**base, "seed": 1, "fit_iterations": 200},  # before fit_budget was recorded
            {**base, "seed": 3, "fit_iterations": 800},
            {**base, "seed": 5, "stage": "capture"},  # ended before its fit: nothing to tell
            {**base, "seed": 7, "fit_iterations": 800, "fit_budget": {"seconds": 0.0, "iterations": 800}},
            {**base, "seed": 9, "fit_iterations": 800, "fit_budget": {"seconds": 60.0, "iterations": 800}},
            {**base, "seed": 11, "fit_iterations": 800, "checkpoint_sha256": "other"},
            {**base, "seed": 13, "fit_iterations": 800, "slot_clearance_mm": 3.0},
        ],
    )
    assert sorted(evaluate.read_results(results, "abc", 9.0, FitBudget(iterations=800))) == [3, 5, 7]
    assert sorted(evaluate.read_results(results, "abc", 9.0, FitBudget(iterations=200))) == [1, 5]
    assert sorted(evaluate.read_results(results, "abc", 9.0, FitBudget(seconds=60.0, iterations=800))) == [3, 5, 9]
    assert evaluate.read_results(tmp_path / "missing.jsonl", "abc", 9.0, FitBudget()) == {}
