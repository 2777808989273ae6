"""Scenes the oracle cannot solve are redrawn, and a seed still names exactly one scene."""

import numpy as np

from mira_sim_bridge.cell import SimCell


def poses_after_reset(answers: list[bool] | None, monkeypatch) -> tuple[dict, int]:
    if answers is not None:
        it = iter(answers)
        monkeypatch.setattr(SimCell, "_layout_solvable", lambda self: next(it))
    with SimCell() as cell:
        cell.reset_task("block-insertion", 7, "out-of-distribution")
        return cell.object_poses(), cell.layout_attempts


def test_an_unsolvable_layout_is_redrawn_from_the_same_generator(monkeypatch):
    first, attempts = poses_after_reset([True], monkeypatch)
    assert attempts == 1
    redrawn, attempts = poses_after_reset([False, True], monkeypatch)
    assert attempts == 2
    assert not np.allclose(first["block"], redrawn["block"])
    again, _ = poses_after_reset([False, True], monkeypatch)
    for name, T in redrawn.items():
        np.testing.assert_array_equal(T, again[name])


def test_real_solvability_check_accepts_a_solvable_scene():
    with SimCell() as cell:
        cell.reset_task("block-insertion", 1, "in-distribution")
        assert cell.layout_attempts == 1
        assert cell._layout_solvable()
