"""A Python script run as a process of its own (a node that can be signalled), and reading its output."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest


def start_python_script(script: str) -> subprocess.Popen:
    """``script`` (dedented) under this interpreter and environment; output merged, as text."""
    return subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(script)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=os.environ.copy(),
    )


def wait_for_line(process: subprocess.Popen, marker: str) -> None:
    """Read the process's output until a line says ``marker`` (other lines, warnings, may come first)."""
    seen = []
    for line in process.stdout:
        if line.strip() == marker:
            return
        seen.append(line)
    pytest.fail(f"the process ended without saying {marker!r}: {''.join(seen)[-1500:]}")
