"""Resolve ``ros2 run <package> <executable>`` without the ros2 CLI.

The pip environment has no ros2cli; this looks the package's prefix up in the ament index,
exactly as ``ros2 run`` does, and returns ``<prefix>/lib/<package>/<executable>``.
"""

from __future__ import annotations

import os
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_prefix


def resolve_executable(package: str, executable: str) -> Path:
    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise LookupError(f"package {package!r} not found in the ament index (is the workspace sourced?)") from None
    path = prefix / "lib" / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        lib = prefix / "lib" / package
        known = sorted(p.name for p in lib.iterdir()) if lib.is_dir() else []
        raise LookupError(f"no executable {executable!r} in package {package!r}; it has {known}")
    return path


def config_file(name: str = "cell.yaml") -> Path:
    """A parameter file shipped in mira_bringup's share/config."""
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("mira_bringup")) / "config" / name
