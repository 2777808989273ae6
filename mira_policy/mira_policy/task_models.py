"""The models a policy node serves, one per task: the ``TASK=PATH`` entries that name them, their
checks, and loading them so that a switch reloads only what changed.

No ROS here: ``policy_node`` is the adapter (parameters, ``/mira/set_task_model``,
``/mira/policy_models``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from mira_common.served_models import task_name_problem
from mira_common.views import PROJECTIONS
from mira_policy.checkpoints import checkpoint_digest, read_run_info, resolve_checkpoint, views_projection
from mira_policy.inference import Policy


@dataclass(frozen=True)
class TaskModel:
    """One task's checkpoint as the node serves it: the policy, or why there is none."""

    task: str
    checkpoint: str
    projection: str  # of the grid rendered for it: its demonstrations' (run.json) unless set
    policy: Policy | None
    load_error: str = ""
    sha256: str = ""  # of the checkpoint file, as evaluation records name it

    def describe(self) -> str:
        if self.policy is None:
            return f"{self.task}: NO MODEL ({self.load_error})"
        return f"{self.task}: model step {self.policy.step} from {self.checkpoint} ({self.projection})"

    def record(self) -> dict:
        """What ``/mira/policy_models`` says of it."""
        if self.policy is None:
            return {"checkpoint": self.checkpoint, "error": self.load_error}
        return {"checkpoint": self.checkpoint, "step": self.policy.step, "sha256": self.sha256,
                "projection": self.projection}  # fmt: skip


def parse_task_checkpoints(entries: list[str] | None) -> tuple[dict[str, str], list[str]]:
    """``TASK=PATH`` entries as a mapping, and what is wrong with the others (each named)."""
    mapping: dict[str, str] = {}
    problems: list[str] = []
    for entry in entries or []:
        task, sep, path = entry.partition("=")
        if not sep or not path:
            problems.append(f"task_checkpoints entry {entry[:80]!r} is not TASK=PATH")
        elif problem := task_name_problem(task):
            problems.append(f"task_checkpoints entry {entry[:80]!r}: {problem}")
        elif task in mapping:
            problems.append(f"task_checkpoints names task {task!r} twice")
        else:
            mapping[task] = path
    return mapping, problems


def checkpoint_file_problem(path: str, field: str) -> str | None:
    """Why ``path`` (relative: to the repository root) names no checkpoint file, or None."""
    try:
        if Path(resolve_checkpoint(path)).is_file():
            return None
    except (OSError, ValueError) as exc:  # a name too long for the file system, a NUL byte
        return f"{field}: {str(exc)[:200]}"
    return f"{field}: no file {path[:200]!r}"


class ModelLoader:
    """Loads checkpoints as the node's settings say (device, place refinement, projection)."""

    def __init__(self, device: str, refine_place: bool, pick_fine_views: int, projection: str = "auto") -> None:
        self.device, self.refine_place, self.pick_fine_views = device, refine_place, pick_fine_views
        self.projection = projection

    def load(self, task: str, checkpoint: str) -> TaskModel:
        """``checkpoint`` for ``task`` (auto projection: its demonstrations', from run.json)."""
        projection = self.projection
        if projection == "auto":
            info = (read_run_info(checkpoint) if checkpoint else None) or {}
            projection = views_projection(info)
        if projection not in PROJECTIONS:
            return TaskModel(task, checkpoint, projection, None,
                             f"projection must be auto or one of {sorted(PROJECTIONS)}, got {projection!r}")  # fmt: skip
        if not checkpoint:
            return TaskModel(
                task, checkpoint, projection, None, "no checkpoint configured (parameter 'checkpoint' is empty)"
            )
        try:
            policy = Policy.from_checkpoint(checkpoint, self.device, self.refine_place, self.pick_fine_views)
            sha256 = checkpoint_digest(Path(checkpoint).read_bytes())
        except Exception as exc:  # any file that is not a checkpoint is refused with the reason
            return TaskModel(
                task, checkpoint, projection, None, f"checkpoint {checkpoint!r} could not be loaded: {exc}"
            )
        return TaskModel(task, checkpoint, projection, policy, sha256=sha256)

    def load_all(
        self,
        checkpoints: Mapping[str, str],
        current: Mapping[str, TaskModel] | None = None,
        staged: Mapping[str, TaskModel] | None = None,
    ) -> dict[str, TaskModel]:
        """A model per ``task -> path``: a ``staged`` one (loaded and checked already) or a loaded one of
        ``current`` for the same unchanged file is kept, the others loaded."""
        models = {}
        for task, path in checkpoints.items():
            path = resolve_checkpoint(path)
            kept = (staged or {}).get(task) or (current or {}).get(task)
            if kept is not None and kept.policy is not None and kept.checkpoint == path and _same_file(kept):
                models[task] = kept
            else:
                models[task] = self.load(task, path)
        return models


def _same_file(model: TaskModel) -> bool:
    try:
        return checkpoint_digest(Path(model.checkpoint).read_bytes()) == model.sha256
    except OSError:
        return False
