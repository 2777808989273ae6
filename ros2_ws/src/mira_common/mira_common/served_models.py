"""Which task models the policy node serves: ``/mira/policy_models`` (std_msgs/String, JSON,
latched), sent at start and after every model switch.

The executor refuses a kit goal naming a task without a model before anything moves, and the
operator console shows the models; neither needs to know where the checkpoints lie.
"""

from __future__ import annotations

import hashlib
import json
import re
import threading
from dataclasses import dataclass, field

from std_msgs.msg import String

from mira_common.driver_state import LATCHED

POLICY_MODELS_TOPIC = "/mira/policy_models"
# A task's name: what the sim cell's registry and the checkpoint directories use.
TASK_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


def checkpoint_digest(data: bytes) -> str:
    """The 16-hex SHA-256 prefix that names a checkpoint's weights in run.json and evaluation records."""
    return hashlib.sha256(data).hexdigest()[:16]


def task_name_problem(task: str) -> str | None:
    """Why ``task`` is not a task name (letters, digits, '-', '_', '.'; at most 64), or None."""
    if TASK_NAME.fullmatch(task):
        return None
    return f"task {task_label(task)} is not a task name (letters, digits, '-', '_' and '.', at most 64)"


def task_label(task: str) -> str:
    """``task`` quoted for a message, cut short: a request may name anything."""
    return repr(task) if len(task) <= 64 else f"{task[:60]!r}... ({len(task)} characters)"


@dataclass(frozen=True)
class ServedModels:
    default_task: str
    # task -> {"checkpoint", "step", "sha256", "projection"} of a loaded model, or {"error": why not}
    models: dict[str, dict] = field(default_factory=dict)

    def to_msg(self) -> String:
        return String(data=json.dumps({"default_task": self.default_task, "models": self.models}))

    @classmethod
    def from_msg(cls, msg: String) -> ServedModels:
        record = json.loads(msg.data)
        return cls(str(record["default_task"]), dict(record["models"]))

    def refusal(self, task: str) -> str | None:
        """Why a query for ``task`` ("": the default) would be refused for want of a model, or None."""
        name = task or self.default_task
        if problem := task_name_problem(name):
            return problem
        model = self.models.get(name)
        if model is None:
            return f"task {task_label(name)} has no model on the policy node (it serves {sorted(self.models)})"
        if "error" in model:
            return f"task {task_label(name)} has no model loaded on the policy node: {model['error']}"
        return None


class ServedModelsListener:
    """The latest ``ServedModels`` the policy node sent (None before it said anything)."""

    def __init__(self, node, callback_group=None) -> None:
        self._lock = threading.Lock()
        self._latest: ServedModels | None = None
        self._arrived = threading.Event()
        self._node = node
        self._sub = node.create_subscription(
            String, POLICY_MODELS_TOPIC, self._on_models, LATCHED, callback_group=callback_group
        )

    def _on_models(self, msg: String) -> None:
        try:
            models = ServedModels.from_msg(msg)
        except (ValueError, KeyError, TypeError):
            return  # not ours to judge; the next message replaces it
        with self._lock:
            self._latest = models
        self._arrived.set()

    @property
    def latest(self) -> ServedModels | None:
        with self._lock:
            return self._latest

    def wait(self, timeout_s: float) -> ServedModels | None:
        """The latest models, waiting up to ``timeout_s`` for the first message (latched: it comes
        as soon as the policy node is discovered)."""
        self._arrived.wait(timeout_s)
        return self.latest

    def close(self) -> None:
        self._node.destroy_subscription(self._sub)
