"""Import a ``bench/`` script as a module in a test (its helpers are tested without running it)."""

from __future__ import annotations

import contextlib
import importlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

BENCH = Path(__file__).resolve().parents[1] / "bench"


@contextlib.contextmanager
def bench_module(name: str) -> Iterator[ModuleType]:
    """``bench/<name>.py`` imported, with ``bench/`` on the path while the block runs."""
    # a bench script picks a DDS domain when imported (bench_common.private_dds_domain): keep this
    # test run's (conftest.py's)
    os.environ["MIRA_BENCH_DOMAIN_ID"] = os.environ["ROS_DOMAIN_ID"]
    sys.path.insert(0, str(BENCH))
    try:
        yield importlib.import_module(name)
    finally:
        sys.path.remove(str(BENCH))
