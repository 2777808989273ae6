"""bench/ablation_graph.py's arms, pairing check and paired counts (the graph run itself: the bench)."""

from __future__ import annotations

from pathlib import Path

import pytest
from bench_modules import bench_module


@pytest.fixture(scope="module")
def ablation_graph():
    with bench_module("ablation_graph") as module:
        yield module


def test_arms_are_named_checkpoints_and_bad_ones_are_refused(ablation_graph, tmp_path, monkeypatch):
    arms = ablation_graph.parse_arms(["full=a/last.pt", "nomv=b/last.pt", "c2f=a/last.pt@coarse_render_factor=2,x=y"])
    assert arms == [
        ("full", Path("a/last.pt"), {}),
        ("nomv", Path("b/last.pt"), {}),
        ("c2f", Path("a/last.pt"), {"coarse_render_factor": 2, "x": "y"}),
    ]
    for bad in (["a/last.pt"], ["=a.pt"], ["full="], ["x=a.pt", "x=b.pt"], ["x=a.pt@oops"]):
        with pytest.raises(ValueError):
            ablation_graph.parse_arms(bad)
    # by default: the shipped checkpoint and the ablations, which a clean clone lacks: the refusal
    # says how to get them
    monkeypatch.setenv("MIRA_ROOT", str(tmp_path))
    with pytest.raises(ValueError, match=r"default arms missing.*git show .*ablation-nomv-2000/last.pt"):
        ablation_graph.parse_arms(None)
    for path in ablation_graph.DEFAULT_ARMS.values():
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_bytes(b"weights")
    default = {name: path for name, path, _ in ablation_graph.parse_arms(None)}
    assert set(default) == set(ablation_graph.DEFAULT_ARMS) and all(p.is_file() for p in default.values())


def test_the_pairs_are_counted_on_the_seeds_both_arms_ran(ablation_graph):
    rows = {
        "a": {1: {"success": True}, 3: {"success": True}, 5: {"success": False}, 7: {"success": True}},
        "b": {1: {"success": True}, 3: {"success": False}, 5: {"success": False}, 9: {"success": True}},
    }
    assert ablation_graph.paired_counts(rows, "a", "b") == {
        "both": 1, "only_a": 1, "only_b": 0, "neither": 1, "other_fit": 0
    }  # fmt: skip


def test_seeds_the_arms_ran_on_different_fits_are_not_pairs(ablation_graph):
    rows = {
        "a": {1: {"success": True, "fit_id": "f1"}, 3: {"success": True, "fit_id": "f3"}},
        "b": {1: {"success": False, "fit_id": "f1"}, 3: {"success": False, "fit_id": "g3"}},
    }
    assert ablation_graph.paired_counts(rows, "a", "b") == {
        "both": 0, "only_a": 1, "only_b": 0, "neither": 0, "other_fit": 1
    }  # fmt: skip
    # records from before fit ids: one fit's arms share its timings and PSNR
    old = {"fit_times_s": {"reset": 1.2, "capture": 17.9, "fit": 157.8}, "fit_psnr_db": 29.0}
    other = {**old, "fit_psnr_db": 28.9}
    assert ablation_graph.fit_key(old) == ablation_graph.fit_key(dict(old))
    assert ablation_graph.fit_key(old) != ablation_graph.fit_key(other)


def test_the_oracle_shift_between_arms_of_a_seed(ablation_graph):
    def pose(x: float) -> list[list[float]]:
        return [[1, 0, 0, x], [0, 1, 0, 0.1], [0, 0, 1, 0.05], [0, 0, 0, 1]]

    first = {"oracle_T_base_tip_pick": pose(0.5)}
    assert ablation_graph.oracle_shift_mm({"oracle_T_base_tip_pick": pose(0.502)}, first) == pytest.approx(2.0)
    assert ablation_graph.oracle_shift_mm({"oracle_T_base_tip_pick": pose(0.5)}, None) is None
    assert ablation_graph.oracle_shift_mm({}, first) is None


def test_a_saved_fit_stands_only_for_its_own_layout_budget_and_slot(ablation_graph, tmp_path):
    budget = {"seconds": 0.0, "iterations": 800}
    scene = {"task": "block-insertion", "distribution": "out-of-distribution", "seed": 7, "success": False,
             "fit_id": "f7", "fit_times_s": {"capture": 18.0, "fit": 90.0}, "fit_psnr_db": 29.1, "fit_iterations": 800}  # fmt: skip
    info = ablation_graph.saved_fit_info(scene, budget, 9.0)
    assert "success" not in info and info["fit_id"] == "f7" and info["fit_times_s"]["fit"] == 90.0
    later = {"task": "block-insertion", "distribution": "out-of-distribution", "seed": 7, "success": False}
    assert ablation_graph.saved_fit_mismatch(info, later, budget, 9.0) is None
    assert "seed 7" in ablation_graph.saved_fit_mismatch(info, {**later, "seed": 9}, budget, 9.0)
    assert "distribution" in ablation_graph.saved_fit_mismatch(
        info, {**later, "distribution": "in-distribution"}, budget, 9.0
    )
    assert "fit_budget" in ablation_graph.saved_fit_mismatch(info, later, {"seconds": 0.0, "iterations": 200}, 9.0)
    assert "slot_clearance_mm" in ablation_graph.saved_fit_mismatch(info, later, budget, 3.0)
    assert "no fit_id" in ablation_graph.saved_fit_mismatch(
        {k: v for k, v in info.items() if k != "fit_id"}, later, budget, 9.0
    )
    assert ablation_graph.saved_fit_path(tmp_path, 7) == tmp_path / "seed-0007.scene"
