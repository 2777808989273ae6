"""Solvable layouts: scenes drawn by ``SimCell.reset_task`` that the ground-truth oracle solves.

A layout the oracle cannot solve with the cell's suction primitive (the arm would hit a raised
part on the way) is redrawn from the same generator, so a seed still names one scene and every
scene has a solution. The bridge builds its scenes this way, so whatever rebuilds one of them
(replays, benchmarks, tests that compare with the bridge) must reset through here too.
"""

from __future__ import annotations

from mira_sim_bridge.cell import SimCell
from mira_sim_bridge.scripted_execution import verify_oracle


def oracle_solves(cell: SimCell) -> bool:
    """Whether a trial run of the oracle solves the fresh scene. No wall-clock limit here: the
    answer must depend on the scene only, never on the machine's load."""
    return verify_oracle(cell, max_trials=4, max_wall_s=float("inf")).verified


def reset_solvable_task(cell: SimCell, name: str, seed: int, distribution: str) -> list[str]:
    """``cell.reset_task``, redrawing layouts that the oracle does not solve (tasks with
    ``needs_solvable_layout``; at most ``mira_sim_bridge.cell.MAX_LAYOUT_ATTEMPTS``); returns object names."""
    return cell.reset_task(name, seed, distribution, layout_accepted=oracle_solves)
