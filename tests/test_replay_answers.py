"""bench/replay_answers.py replays recorded answers in the seed's scene and tells a wrong place from a right one."""

from __future__ import annotations

import json

import numpy as np
import pytest
from bench_modules import bench_module

SEED = 3


@pytest.fixture(scope="module")
def replay_answers():
    with bench_module("replay_answers") as module:
        yield module


def test_the_oracle_answers_seat_and_a_half_turned_place_is_told_apart(replay_answers, tmp_path):
    from bench_common import sim_cell_config

    from mira_sim_bridge.cell import SimCell
    from mira_sim_bridge.layouts import reset_solvable_task
    from mira_sim_bridge.scripted_execution import ExecutionConfig, WaypointExecutor, verify_oracle

    with SimCell(sim_cell_config(9.0)) as cell:
        reset_solvable_task(cell, "block-insertion", SEED, "in-distribution")
        oracle = verify_oracle(cell, max_trials=2).poses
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


# Out-of-distribution test seed 53 of the pickrelief-mask-600 evaluation (2026-12-21): refused in the
# graph ("the nearest solution swings joint 4 by 3.74 rad"), before executors tried cup turns.
SEED53 = {
    "task": "block-insertion",
    "distribution": "out-of-distribution",
    "seed": 53,
    "success": False,
    "slot_clearance_mm": 9.0,
    "T_base_tip_pick": [[0.0, 0.707107, -0.707107, 0.435867], [1.0, 0.0, 0.0, 0.14375],
                        [0.0, -0.707107, -0.707107, 0.068449], [0.0, 0.0, 0.0, 1.0]],
    "T_base_tip_place": [[0.695328, -0.557146, 0.45399, 0.46179], [-0.704176, -0.654466, 0.275336, -0.210362],
                         [0.143719, -0.511138, -0.847398, 0.09205], [0.0, 0.0, 0.0, 1.0]],
}  # fmt: skip


def test_from_where_the_capture_leaves_the_arm_a_cup_turn_seats_a_refused_episode(replay_answers):
    from bench_common import sim_cell_config

    from mira_common.primitive_planning import PrimitivePlanningError
    from mira_common.suction_primitive import plan_suction_primitive
    from mira_sim_bridge.cell import SimCell
    from mira_sim_bridge.layouts import reset_solvable_task
    from mira_sim_bridge.scripted_execution import ExecutionConfig, WaypointExecutor

    executor = WaypointExecutor(SimCell(sim_cell_config(9.0)), config=ExecutionConfig(stop_when_blocked=True))
    try:
        cell = executor.cell
        reset_solvable_task(cell, "block-insertion", 53, "out-of-distribution")  # the graph's scene
        q_after_capture = replay_answers.arm_after_capture(cell.joint_positions())
        # As the graph found: the primitive as asked is refused from there ...
        unturned = plan_suction_primitive(np.array(SEED53["T_base_tip_pick"]), np.array(SEED53["T_base_tip_place"]))
        with pytest.raises(PrimitivePlanningError, match="swings joint 4"):
            executor.planner.solve(unturned, q_after_capture)
        # ... and with the cup turned it runs, and the part is seated.
        row = replay_answers.replay(executor, SEED53, after_capture=True)
    finally:
        executor.cell.close()
    assert row["cup_turn_deg"] not in (None, 0), row["replay_message"]
    assert row["replay_success"], row["replay_message"]
