"""Task registry: a new task family is a module plus one line here."""

from __future__ import annotations

from mira_sim_bridge.tasks.base import OraclePoses, SceneObject, Task, TaskEvaluation
from mira_sim_bridge.tasks.block_insertion import BlockInsertion
from mira_sim_bridge.tasks.calibration_markers import CalibrationMarkers
from mira_sim_bridge.tasks.charuco_board import CharucoBoardScene
from mira_sim_bridge.tasks.place_red_in_green import PlaceRedInGreen

TASKS: dict[str, type[Task]] = {
    BlockInsertion.name: BlockInsertion,
    PlaceRedInGreen.name: PlaceRedInGreen,
    CalibrationMarkers.name: CalibrationMarkers,
    CharucoBoardScene.name: CharucoBoardScene,
}


def make_task(name: str, **options) -> Task:
    """A fresh task of family ``name``; ``options`` go to its constructor (e.g. block-insertion's
    ``slot_clearance_m``)."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(sorted(TASKS))}")
    return TASKS[name](**options)


__all__ = ["TASKS", "OraclePoses", "SceneObject", "Task", "TaskEvaluation", "make_task"]
