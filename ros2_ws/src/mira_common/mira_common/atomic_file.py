"""Files that appear whole or not at all: written beside their place, synced, then renamed over it.

Checkpoints, saved NeRF fits, run records and cached textures are read by other processes (and
by the next run after a crash) while they are being written; a reader sees the old file or the
new one, never part of one, and a failed write leaves no temporary file behind.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO


@contextmanager
def atomic_write(path: Path | str, mode: str = "wb") -> Iterator[IO]:
    """An open temporary file in ``path``'s directory (``mode`` "wb" or "w"); when the block ends
    without an exception it is synced and renamed to ``path``, else removed."""
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_write writes new files only ('wb' or 'w'), not {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # A unique name: several processes may write the same file at once (the last rename wins).
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would hide the file from the cell's other users
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
