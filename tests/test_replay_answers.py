"""bench/replay_answers.py replays recorded answers in the seed's scene and tells a wrong place from a right one."""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"
SEED = 3


@pytest.fixture(scope="module")
def replay_answers():
    sys.path.insert(0, str(BENCH))
    try:
        yield importlib.import_module("replay_answers")
    finally:
        sys.path.remove(str(BENCH))


def test_the_oracle_answers_seat_and_a_half_turned_place_is_told_apart(replay_answers, tmp_path):
    from bench_common import sim_cell_config

    from mira_sim_bridge.cell import SimCell
    from mira_sim_bridge.scripted_execution import ExecutionConfig, WaypointExecutor

    with SimCell(sim_cell_config(9.0)) as cell:
        cell.reset_task("block-insertion", SEED, "in-distribution")
        oracle = cell.verified_oracle(max_trials=2).poses
    T_place_turned = oracle.T_base_tip_place.copy()
    T_place_turned[:3, :3] = T_place_turned[:3, :3] @ np.diag([-1.0, -1.0, 1.0])  # half a turn about the tip axis
    base = {"task": "block-insertion", "distribution": "in-distribution", "seed": SEED, "slot_clearance_mm": 9.0}
    right = {**base, "success": True, "T_base_tip_pick": oracle.T_base_tip_pick.tolist(),
             "T_base_tip_place": oracle.T_base_tip_place.tolist()}  # fmt: skip
    turned = {**right, "success": False, "T_base_tip_place": T_place_turned.tolist()}
    results = tmp_path / "episodes.jsonl"
    results.write_text(json.dumps(right) + "\n" + json.dumps({**base, "seed": 99, "success": False}) + "\n")
    # failures only by default; a record without answers is skipped
    assert replay_answers.read_records(results, None, False) == []
    assert [r["seed"] for r in replay_answers.read_records(results, None, True)] == [SEED]

    executor = WaypointExecutor(SimCell(sim_cell_config(9.0)), config=ExecutionConfig(stop_when_blocked=True))
    try:
        good = replay_answers.replay(executor, right)
        bad = replay_answers.replay(executor, turned)
    finally:
        executor.cell.close()
    assert good["replay_success"], good["replay_message"]
    assert good["transfer_across_mm"] < 1.0 and abs(good["transfer_twist_deg"]) < 1.0
    assert good["lost"] == ""
    names = [t["name"] for t in good["trace"]]
    assert names[:3] == ["pre_pick", "pick", "lift"] and names[-1] == "retreat"
    held = {t["name"]: t["held"] for t in good["trace"]}
    assert held["lift"] and held["transfer"] and not held["retreat"]
    released = {t["name"]: t["released"] for t in good["trace"]}
    assert not released["transfer"] and released["place"] and released["retreat"]  # the place switches suction off
    assert good["trace"][-1]["part_across_mm"] < 9.0  # released into the slot
    assert not bad["replay_success"]
    assert abs(abs(bad["transfer_twist_deg"]) - 180.0) < 1.0
