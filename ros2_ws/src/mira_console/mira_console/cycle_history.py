"""The console's record of kit cycles: one JSON line per cycle in the cell's data directory, so
the history survives a page reload and a console restart. An operator's verdict on a real cell
(seated or not, where no simulator judges) is appended as a line of its own that names the
cycle, so nothing written is ever rewritten.
"""

from __future__ import annotations

import json
import os
import re
import threading
import time
import uuid
from pathlib import Path

from mira_common.atomic_file import atomic_write

MAX_LINE_BYTES = 64 * 1024
PICTURES = ("pick_view", "pick_value", "place_view", "place_value")  # the policy's answer, as PNGs
CYCLE_ID = re.compile(r"[0-9a-f]{12}")


def new_cycle_id() -> str:
    return uuid.uuid4().hex[:12]


class CycleHistory:
    def __init__(self, path: Path) -> None:
        self.path = path
        self._lock = threading.Lock()
        self._cached: tuple[tuple, list[dict]] | None = None
        path.parent.mkdir(parents=True, exist_ok=True)

    def _append(self, record: dict) -> None:
        line = json.dumps(record, sort_keys=True) + "\n"
        with self._lock, open(self.path, "a+b") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() > 0:
                f.seek(-1, os.SEEK_END)
                if f.read(1) != b"\n":  # a line cut by a kill: end it, or this one would join it
                    line = "\n" + line
            f.write(line.encode())
            f.flush()
            os.fsync(f.fileno())

    def add_cycle(self, cycle: dict) -> str:
        """Store a finished cycle (its result fields); returns its id."""
        cycle_id = cycle.get("id") or new_cycle_id()
        self._append({"kind": "cycle", "id": cycle_id, "ended_at_s": time.time(), **cycle})
        return cycle_id

    def mark(self, cycle_id: str, seated: bool, by: str = "operator") -> None:
        """The operator's verdict on a cycle; ValueError for an id not in the history."""
        if not any(c["id"] == cycle_id for c in self.recent(10_000)):
            raise ValueError(f"no cycle {cycle_id!r} in the history")
        self._append({"kind": "mark", "id": cycle_id, "seated": bool(seated), "by": by, "at_s": time.time()})

    def _picture_path(self, cycle_id: str, name: str) -> Path:
        if not CYCLE_ID.fullmatch(cycle_id) or name not in PICTURES:
            raise ValueError(f"no picture {name!r} of cycle {cycle_id!r}")
        return self.path.parent / "cycles" / cycle_id / f"{name}.png"

    def save_picture(self, cycle_id: str, name: str, png: bytes) -> None:
        with atomic_write(self._picture_path(cycle_id, name)) as f:
            f.write(png)

    def picture(self, cycle_id: str, name: str) -> bytes | None:
        """A stored picture's PNG, None if there is none (or the id or name is not one)."""
        try:
            return self._picture_path(cycle_id, name).read_bytes()
        except (ValueError, OSError):
            return None

    def recent(self, n: int = 20) -> list[dict]:
        """The last ``n`` cycles, newest first, each with its latest operator mark (``operator_seated``)."""
        try:
            stat = self.path.stat()
        except FileNotFoundError:
            return []
        key = (stat.st_size, stat.st_mtime_ns, n)
        if self._cached is not None and self._cached[0] == key:  # every page asks several times a second
            return [dict(c) for c in self._cached[1]]
        cycles: dict[str, dict] = {}
        order: list[str] = []
        with self._lock, open(self.path, encoding="utf-8") as f:
            for line in f:
                if len(line) > MAX_LINE_BYTES:
                    continue
                try:
                    record = json.loads(line)
                except ValueError:  # a line cut by a kill mid-write: the others still count
                    continue
                if record.get("kind") == "cycle":
                    cycles[record["id"]] = record
                    order.append(record["id"])
                elif record.get("kind") == "mark" and record.get("id") in cycles:
                    cycles[record["id"]]["operator_seated"] = record["seated"]
        recent = [cycles[i] for i in reversed(order[-n:])]
        self._cached = (key, recent)
        return [dict(c) for c in recent]
