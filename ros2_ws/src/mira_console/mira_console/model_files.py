"""The checkpoints on disk the console offers to serve: every ``<root>/<name>/last.pt`` under the
cell's data (``data/checkpoints``) and the shipped ``checkpoints/``, with what their records say.

Read from the files only (``run.json``, ``MODEL_CARD.md``): the console loads no model, and it
names a checkpoint by the same SHA-256 prefix the evaluation records and the policy node use.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass
from pathlib import Path

from mira_common.served_models import checkpoint_digest

CHECKPOINT_NAME = "last.pt"
CARD_NAME = "MODEL_CARD.md"
_DEMOS_SUFFIX = re.compile(r"-\d+demos$")


@dataclass(frozen=True)
class ModelFile:
    path: str  # of last.pt, absolute: what /mira/set_task_model is sent
    task: str  # from run.json, else the directory's name without its -<N>demos
    name: str  # the directory's name
    sha256: str
    recipe: str  # run.json's recipe_name, "" when it names none
    card: str  # MODEL_CARD.md's text, "" when there is none

    def summary(self) -> dict:
        """What the page is sent: the card's text is fetched on its own (``/model-card/<sha256>``)."""
        return {**{k: v for k, v in asdict(self).items() if k != "card"}, "has_card": bool(self.card)}


class ModelFiles:
    """Scans the roots; digests are kept per (path, size, mtime), so a rescan reads only new files."""

    def __init__(self, roots: list[Path]) -> None:
        self.roots = roots
        self._digests: dict[tuple[str, int, int], str] = {}

    def digest(self, path: Path) -> str:
        stat = path.stat()
        key = (str(path), stat.st_size, stat.st_mtime_ns)
        if key not in self._digests:
            self._digests[key] = checkpoint_digest(path.read_bytes())
        return self._digests[key]

    def scan(self) -> list[ModelFile]:
        found = []
        for root in self.roots:
            for checkpoint in sorted(root.glob(f"*/{CHECKPOINT_NAME}")):
                try:
                    found.append(self.describe(checkpoint))
                except Exception:  # half-written, unreadable or not ours: not offered until it is whole
                    continue
        return found

    def describe(self, checkpoint: Path) -> ModelFile:
        directory = checkpoint.parent
        run_file, card_file = directory / "run.json", directory / CARD_NAME
        info = json.loads(run_file.read_text()) if run_file.is_file() else {}
        if not isinstance(info, dict):
            raise ValueError(f"{run_file} is not a run record")
        task = str(info.get("task") or _DEMOS_SUFFIX.sub("", directory.name))
        card = card_file.read_text() if card_file.is_file() else ""
        recipe = str(info.get("recipe_name") or "")
        return ModelFile(str(checkpoint.resolve()), task, directory.name, self.digest(checkpoint), recipe, card)
