"""Tasks: registry, distributions, determinism, and the oracle solving each task in the loop.

MIRA_ORACLE_SEEDS=20 python -m pytest test/test_tasks.py -k oracle   # the full 20-seed measurement
"""

from __future__ import annotations

import os

import numpy as np
import pybullet as pb
import pytest

from mira_common.frames import quat_xyzw_from_rotation, rotated_about_point, rotation_about_axis
from mira_sim_bridge.cell import SimCell, SimCellConfig
from mira_sim_bridge.layouts import reset_solvable_task
from mira_sim_bridge.pose_distribution import DISTRIBUTIONS, sample_tilt
from mira_sim_bridge.scripted_execution import (
    ExecutionConfig,
    WaypointExecutor,
    run_oracle_episode,
    run_pick_and_place,
    verify_oracle,
)
from mira_sim_bridge.tasks import TASKS, make_task

ORACLE_SEEDS = int(os.environ.get("MIRA_ORACLE_SEEDS", "3"))
PICK_AND_PLACE_TASKS = ("block-insertion", "place-red-in-green")


@pytest.fixture(scope="module")
def cell():
    sim = SimCell()
    yield sim
    sim.close()


@pytest.fixture(scope="module")
def seed4_oracle(cell):
    """block-insertion seed 4's verified oracle poses, solved once for the replay-style tests."""
    reset_solvable_task(cell, "block-insertion", 4, "in-distribution")
    return verify_oracle(cell, WaypointExecutor(cell)).poses


def test_registry_and_invalid_names(cell):
    assert {"block-insertion", "place-red-in-green"} <= set(TASKS)
    with pytest.raises(ValueError, match="block-insertion"):
        make_task("stack-everything")
    with pytest.raises(ValueError, match="valid tasks"):
        cell.reset_task("nope", 0, "in-distribution")
    with pytest.raises(ValueError, match="in-distribution, out-of-distribution"):
        cell.reset_task("block-insertion", 0, "sideways")


def test_tilt_distributions():
    rng = np.random.default_rng(0)
    inside = np.array([sample_tilt(rng, "in-distribution") for _ in range(500)])
    assert np.all(np.abs(inside[:, :2]) <= np.radians(30.0)) and np.abs(inside[:, :2]).max() > np.radians(28)
    outside = np.array([sample_tilt(rng, "out-of-distribution") for _ in range(500)])
    magnitudes = np.abs(outside[:, :2])
    assert np.all((magnitudes >= np.radians(30.0)) & (magnitudes <= np.radians(45.0)))
    assert (outside[:, :2] > 0).mean() == pytest.approx(0.5, abs=0.08)
    for yaws in (inside[:, 2], outside[:, 2]):
        assert np.all(np.abs(yaws) <= np.pi) and yaws.min() < -2.9 and yaws.max() > 2.9
    with pytest.raises(ValueError, match="valid values"):
        sample_tilt(rng, "uniform")


@pytest.mark.parametrize("task", PICK_AND_PLACE_TASKS)
def test_untouched_scene_fails_and_same_seed_repeats(task):
    poses = []
    for _ in range(2):
        with SimCell() as sim:
            sim.reset_task(task, 7, "out-of-distribution")
            assert not sim.evaluate().success
            poses.append(sim.object_poses())
    assert poses[0].keys() == poses[1].keys()
    for name in poses[0]:
        assert np.array_equal(poses[0][name], poses[1][name]), name
    with SimCell() as sim:
        sim.reset_task(task, 8, "out-of-distribution")
        other = sim.object_poses()
    assert any(not np.allclose(other[name], poses[0][name]) for name in poses[0] if name in other)


def test_reset_task_removes_the_old_bodies(cell):
    import pybullet as p

    cell.reset_task("place-red-in-green", 3, "in-distribution")
    old_ids = [obj.body_id for obj in cell.task.objects]
    n_before = p.getNumBodies(physicsClientId=cell.client_id)
    names = cell.reset_task("block-insertion", 3, "in-distribution")
    assert "block" in names and "red_block" not in names and cell.task_name == "block-insertion"
    assert p.getNumBodies(physicsClientId=cell.client_id) == n_before - len(old_ids) + len(cell.task.objects)
    live = {
        p.getBodyUniqueId(i, physicsClientId=cell.client_id)
        for i in range(p.getNumBodies(physicsClientId=cell.client_id))
    }
    assert not (set(old_ids) - {obj.body_id for obj in cell.task.objects}) & live
    assert cell.grasped_object() is None and not cell.suction_on


def test_parts_do_not_creep_after_settling(cell):
    for task in PICK_AND_PLACE_TASKS:
        cell.reset_task(task, 4, "out-of-distribution")
        before = cell.object_poses()
        cell.step(int(5 * cell.config.physics_hz))
        after = cell.object_poses()
        for name in before:
            assert np.linalg.norm(after[name][:3, 3] - before[name][:3, 3]) < 2e-4, name


@pytest.mark.parametrize("distribution", DISTRIBUTIONS)
@pytest.mark.parametrize("task", PICK_AND_PLACE_TASKS)
def test_oracle_solves_the_task(cell, task, distribution):
    executor = WaypointExecutor(cell)
    failures = []
    for seed in range(100, 100 + ORACLE_SEEDS):
        reset_solvable_task(cell, task, seed, distribution)  # the bridge's scene
        episode = run_oracle_episode(cell, executor)
        if not episode.evaluation.success:
            failures.append(f"seed {seed}: {episode.execution.message}; {episode.evaluation.message}")
    allowed = ORACLE_SEEDS // 20  # at least 19 of 20
    assert len(failures) <= allowed, failures


def test_pick_and_place_is_judged_by_what_happened(cell, seed4_oracle):
    """The oracle's poses solve a scene rebuilt from its seed; a pick beside the part grips nothing
    (policy_fit's replay counts picks and successes this way)."""
    executor, poses = WaypointExecutor(cell), seed4_oracle
    reset_solvable_task(cell, "block-insertion", 4, "in-distribution")  # the same scene again, as a replay sees it
    good = run_pick_and_place(cell, poses.T_base_tip_pick, poses.T_base_tip_place, executor)
    assert good.picked and good.success, good
    # 10 cm sideways, away from the slot: over the table, nothing to grip
    away = poses.T_base_tip_pick[:2, 3] - poses.T_base_tip_place[:2, 3]
    sideways = np.array([-away[1], away[0], 0.0]) / np.linalg.norm(away)
    if sideways @ poses.T_base_tip_pick[:3, 3] > 0:
        sideways = -sideways  # towards the base's x axis keeps the pick in reach
    beside = poses.T_base_tip_pick.copy()
    beside[:3, 3] += 0.10 * sideways
    reset_solvable_task(cell, "block-insertion", 4, "in-distribution")
    missed = run_pick_and_place(cell, beside, poses.T_base_tip_place, executor)
    assert not missed.picked and not missed.success, missed
    assert "did not grip" in missed.execution.message or "touched nothing" in missed.execution.message


def test_a_blocked_place_stops_with_the_part_held(cell, seed4_oracle):
    """With stop_when_blocked (policy_fit's replay) the executor stops where the ROS executor's arm
    client does: a place 3 cm into the slot's floor is not reached, the part stays held."""
    executor, poses = WaypointExecutor(cell, config=ExecutionConfig(stop_when_blocked=True)), seed4_oracle
    reset_solvable_task(cell, "block-insertion", 4, "in-distribution")
    good = run_pick_and_place(cell, poses.T_base_tip_pick, poses.T_base_tip_place, executor)
    assert good.success, good  # unblocked moves are reached
    too_deep = poses.T_base_tip_place.copy()
    too_deep[:3, 3] += too_deep[:3, 2] * 0.03  # tip z points into the surface
    reset_solvable_task(cell, "block-insertion", 4, "in-distribution")
    blocked = run_pick_and_place(cell, poses.T_base_tip_pick, too_deep, executor)
    assert blocked.picked and not blocked.success, blocked
    assert blocked.execution.message.startswith("place: target not reached"), blocked.execution.message
    assert "part still held" in blocked.execution.message


def twisted_about_goal(T_base_tip_place: np.ndarray, T_base_goal: np.ndarray, angle_rad: float) -> np.ndarray:
    """The place tip pose turned about the goal's z axis through the tip point."""
    R = rotation_about_axis(T_base_goal[:3, 2], angle_rad)
    return rotated_about_point(T_base_tip_place, R, T_base_tip_place[:3, 3])


def test_the_default_slot_forgives_a_twist_the_tight_one_does_not(cell):
    """The default slot (9 mm a side, as Ravens' fixture) takes the L turned 8 deg from the oracle's
    place; the 3 mm slot of the earlier scores does not (docs/design_notes.md). Same seed, same
    layout."""
    with pytest.raises(ValueError, match="slot_clearance_m"):
        make_task("block-insertion", slot_clearance_m=0.0)
    tight = SimCell(SimCellConfig(task_options={"block-insertion": {"slot_clearance_m": 0.003}}))
    try:
        outcomes, blocks = {}, {}
        for name, sim in (("default", cell), ("tight", tight)):
            reset_solvable_task(sim, "block-insertion", 4, "in-distribution")
            blocks[name] = sim.object_poses()["block"]
            executor = WaypointExecutor(sim, config=ExecutionConfig(stop_when_blocked=True))
            poses = verify_oracle(sim, executor).poses
            T_twisted = twisted_about_goal(poses.T_base_tip_place, sim.task.T_base_goal, np.radians(8.0))
            outcomes[name] = run_pick_and_place(sim, poses.T_base_tip_pick, T_twisted, executor)
        assert np.allclose(blocks["default"], blocks["tight"])  # the seed names the same layout
        assert outcomes["default"].success, outcomes["default"]
        assert not outcomes["tight"].success, outcomes["tight"]
    finally:
        tight.close()


def test_a_block_resting_anywhere_in_the_slot_is_seated(cell):
    """A tilted 9 mm slot lets the block slide into its downhill corner, 11 mm from the goal's
    centre: seated. The same offset lifted onto the walls, or beyond the clearance, is not."""
    cell.reset_task("block-insertion", 4, "in-distribution")
    T_goal, block = cell.task.T_base_goal, cell.task.body("block")
    quaternion_xyzw = quat_xyzw_from_rotation(T_goal[:3, :3])
    outcomes = {}
    for name, offset_goal_m in {
        "corner": (0.008, 0.008, 0.0),
        "on the walls": (0.008, 0.008, 0.02),
        "past the clearance": (0.011, 0.0, 0.0),
    }.items():
        position = T_goal[:3, 3] + T_goal[:3, :3] @ np.array(offset_goal_m)
        pb.resetBasePositionAndOrientation(block, position, quaternion_xyzw, physicsClientId=cell.client_id)
        outcomes[name] = cell.evaluate()
    assert outcomes["corner"].success and outcomes["corner"].position_error_m > 0.011, outcomes["corner"]
    assert not outcomes["on the walls"].success, outcomes["on the walls"]
    assert not outcomes["past the clearance"].success, outcomes["past the clearance"]
