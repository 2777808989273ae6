"""The cell's data directory, and the confinement of every path a request names to it.

Any process on the DDS domain may call the graph's services, so a path in a request (a scene file
to save or load, a capture set to read or write) is a name under the data directory or a path
inside it; anything that resolves elsewhere (``..``, an absolute path outside, a symbolic link
pointing out) is refused with the reason, before anything is read or written.
"""

from __future__ import annotations

import os
from pathlib import Path

DATA_DIR_ENV = "MIRA_DATA_DIR"
MAX_PATH_CHARS = 4096  # Linux's PATH_MAX


class PathRefused(ValueError):
    """A request's path resolves outside the cell's data directory."""


def repository_root() -> Path:
    """``$MIRA_ROOT`` (env.sh sets it), else the working directory."""
    return Path(os.environ.get("MIRA_ROOT", "."))


def cell_data_dir(parameter: str = "") -> Path:
    """``parameter`` (a node's ``data_dir``) when set, else ``$MIRA_DATA_DIR``, else
    ``$MIRA_ROOT/data`` (env.sh sets MIRA_ROOT), else ``./data``."""
    if parameter:
        return Path(parameter).expanduser()
    if os.environ.get(DATA_DIR_ENV):
        return Path(os.environ[DATA_DIR_ENV]).expanduser()
    return repository_root() / "data"


def confined_path(requested: str, data_dir: Path, field: str) -> Path:
    """``requested`` (relative: under ``data_dir``) resolved with its links followed, if it lies
    inside ``data_dir``; ``PathRefused`` naming ``field`` otherwise."""
    if not requested:
        raise PathRefused(f"{field}: no path given")
    if "\0" in requested:
        raise PathRefused(f"{field}: the path holds a NUL byte")
    if len(requested) > MAX_PATH_CHARS:
        raise PathRefused(f"{field}: a path of {len(requested)} characters is longer than {MAX_PATH_CHARS}")
    root = data_dir.resolve()
    candidate = Path(requested).expanduser()
    resolved = (candidate if candidate.is_absolute() else root / candidate).resolve()
    if resolved != root and root not in resolved.parents:
        raise PathRefused(f"{field}: {requested!r} is outside the cell's data directory {root}")
    return resolved
