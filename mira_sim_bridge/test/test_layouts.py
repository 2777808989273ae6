"""Scenes the judge rejects are redrawn, a seed still names exactly one scene, and the cell itself
knows nothing of how a layout is judged."""

import ast
from pathlib import Path

import numpy as np

from mira_sim_bridge import cell as cell_module
from mira_sim_bridge.cell import SimCell
from mira_sim_bridge.layouts import oracle_solves, reset_solvable_task


def poses_after_reset(answers: list[bool]) -> tuple[dict, int, int]:
    """Poses and layout_attempts after block-insertion seed 7 with these judgements, in order,
    and how many judgements were asked for."""
    it = iter(answers)
    asked = []

    def layout_accepted(cell: SimCell) -> bool:
        asked.append(cell)
        return next(it)

    with SimCell() as cell:
        cell.reset_task("block-insertion", 7, "out-of-distribution", layout_accepted=layout_accepted)
        assert all(judged is cell for judged in asked)
        return cell.object_poses(), cell.layout_attempts, len(asked)


def test_a_rejected_layout_is_redrawn_from_the_same_generator():
    first, attempts, asked = poses_after_reset([True])
    assert attempts == 1 and asked == 1
    redrawn, attempts, asked = poses_after_reset([False, True])
    assert attempts == 2 and asked == 2
    assert not np.allclose(first["block"], redrawn["block"])
    again, _, _ = poses_after_reset([False, True])
    for name, T in redrawn.items():
        np.testing.assert_array_equal(T, again[name])


def test_without_a_judge_the_first_layout_is_kept():
    first, _, _ = poses_after_reset([True])
    with SimCell() as cell:
        cell.reset_task("block-insertion", 7, "out-of-distribution")
        assert cell.layout_attempts == 1
        for name, T in cell.object_poses().items():
            np.testing.assert_array_equal(T, first[name])


def test_real_solvability_check_accepts_a_solvable_scene():
    with SimCell() as cell:
        reset_solvable_task(cell, "block-insertion", 1, "in-distribution")
        assert cell.layout_attempts == 1
        assert oracle_solves(cell)


def test_the_cell_does_not_import_how_layouts_are_judged():
    """scripted_execution drives a SimCell and layouts uses both: cell.py importing either (even
    lazily or for type checking) would make a circle."""
    tree = ast.parse(Path(cell_module.__file__).read_text())
    forbidden = {"mira_sim_bridge.scripted_execution", "mira_sim_bridge.layouts"}
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level:  # relative to the package
                module = "mira_sim_bridge" + ("." + module if module else "")
            imported.add(module)
            imported |= {f"{module}.{alias.name}" for alias in node.names}
    assert not imported & forbidden, imported & forbidden
