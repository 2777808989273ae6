"""SimCell: kinematics agree with Pinocchio, joints track, suction needs contact, cameras read truth."""

from __future__ import annotations

import tempfile

import numpy as np
import pytest

from mira_common.frames import make_transform, pose_error, translation
from mira_common.suction_primitive import plan_suction_primitive
from mira_common.ur5 import HOME_JOINT_POSITIONS, UR5Model
from mira_sim_bridge.cell import SimCell
from mira_sim_bridge.scripted_execution import WaypointExecutor


@pytest.fixture(scope="module")
def cell():
    sim = SimCell()
    yield sim
    sim.close()


@pytest.fixture(scope="module")
def model():
    return UR5Model()


def test_fk_of_tip_and_camera_agrees_with_pinocchio(cell, model):
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = HOME_JOINT_POSITIONS + rng.uniform(-0.6, 0.6, 6)
        cell.reset_joints(q)
        assert np.allclose(cell.joint_positions(), q)
        for T_true, T_flange_frame in (
            (cell.true_tip_pose(), cell.config.T_flange_tip),
            (cell.true_camera_pose(), cell.config.T_flange_camera),
        ):
            position_error, rotation_error = pose_error(T_true, model.fk(q, T_flange_frame))
            assert position_error < 1e-6 and rotation_error < 1e-6


def test_position_control_tracks_under_gravity(cell):
    cell.reset_joints(HOME_JOINT_POSITIONS)
    q = HOME_JOINT_POSITIONS + np.array([0.3, -0.2, 0.4, 0.3, -0.5, 1.0])
    cell.set_joint_targets(q)
    start = cell.time_s
    cell.step(480)
    assert cell.time_s - start == pytest.approx(2.0)
    assert np.max(np.abs(cell.joint_positions() - q)) < 1e-4
    assert np.max(np.abs(cell.joint_velocities())) < 1e-3
    with pytest.raises(ValueError):
        cell.set_joint_targets(np.zeros(5))


def test_suction_grips_only_on_contact(cell, model):
    cell.reset_task("place-red-in-green", 1, "in-distribution")
    oracle = cell.oracle()
    executor = WaypointExecutor(cell, model)
    above = oracle.T_base_tip_pick @ translation((0.0, 0.0, -0.01))  # 1 cm above the top face
    waypoints = plan_suction_primitive(oracle.T_base_tip_pick, oracle.T_base_tip_place)
    assert executor.execute(waypoints[:1]).success  # pre-pick
    q_above = executor._ik(above, cell.joint_targets())
    executor._joint_move(q_above)
    cell.step(60)
    assert not cell.cup_in_contact()
    message = cell.set_suction(True)
    cell.step(120)
    assert cell.grasped_object() is None and "nothing" in message
    # Now touch it: suction (still on) grips.
    result = executor.execute(waypoints[1:3])  # pick (until contact), lift
    assert result.success, result.message
    assert cell.grasped_object() == "red_block"
    lifted = cell.object_poses()["red_block"][2, 3]
    assert lifted > oracle.T_base_tip_pick[2, 3] + 0.1  # it came up with the cup
    assert "released red_block" in cell.set_suction(False)
    assert cell.grasped_object() is None and not cell.suction_on


def test_fixtures_never_attach(cell):
    cell.reset_task("block-insertion", 2, "in-distribution")
    cell.set_suction(True)
    cell.step(10)
    assert not cell.task.is_movable(cell.task.body("fixture"))
    assert not cell.task.is_movable(cell.table_id)
    cell.set_suction(False)


def test_camera_render_comes_from_the_true_pose(cell):
    cell.reset_task("place-red-in-green", 0, "in-distribution")
    rgb, depth = cell.render_camera()
    K = cell.config.intrinsics
    assert rgb.shape == (K.height, K.width, 3) and depth.shape == (K.height, K.width)
    # Straight ahead of the camera (looking down from home) the table top is at the camera's height
    # divided by the optical axis' downward component, unless a part is in the way.
    T = cell.true_camera_pose()
    expected = T[2, 3] / -T[2, 2]
    center_depth = depth[K.height // 2, K.width // 2]
    assert center_depth <= expected + 2e-3
    view = make_transform(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]), (0.5, 0.0, 0.5))
    _, top = cell.render_orthographic(view, 64, 32, 0.015, 0.0, 1.0)
    assert np.min(top) < 0.5 and np.max(top) <= 0.5 + 1e-3  # parts above the table, table at 0.5


def test_a_still_scene_is_rendered_once_and_any_change_renders_again(cell):
    cell.reset_task("block-insertion", 3, "in-distribution")
    cell.step(240)
    first_rgb, _ = cell.render_camera()
    renders = cell.camera_renders
    for _ in range(5):
        cell.step(48)  # a second of holding still, as between the cycle's moves
        rgb, _ = cell.render_camera()
    assert cell.camera_renders == renders
    np.testing.assert_array_equal(rgb, first_rgb)
    # The arm moving (the view changes) and a new scene (same body count, other poses) render anew.
    q = cell.joint_positions()
    cell.reset_joints(q + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.05]))
    moved_rgb, _ = cell.render_camera()
    assert cell.camera_renders == renders + 1 and not np.array_equal(moved_rgb, first_rgb)
    cell.reset_joints(q)
    cell.reset_task("block-insertion", 4, "in-distribution")
    new_scene_rgb, _ = cell.render_camera()
    assert cell.camera_renders == renders + 2 and not np.array_equal(new_scene_rgb, first_rgb)
    # What the cache returns is what rendering gives.
    cell._camera_frame = None
    np.testing.assert_array_equal(cell.render_camera()[0], new_scene_rgb)


def test_a_cell_leaves_no_files_behind(tmp_path, monkeypatch):
    # Every bridge start wrote a URDF into a temporary directory of its own and kept it: 391 of
    # them in /tmp after two days of tests and evaluations.
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    sim = SimCell()
    try:
        assert sim.robot_id >= 0 and sim.cup_link >= 0  # loaded, links found
    finally:
        sim.close()
    # (the table's texture is a cache shared by every cell, one file per texture)
    assert [f.name for f in tmp_path.iterdir() if not f.name.startswith("mira_table_texture_")] == []
