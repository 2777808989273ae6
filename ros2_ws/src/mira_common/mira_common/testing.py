"""Helpers the test suites of every package and the benchmarks share: a node spun in a context of
its own, a Python script run as a node process that can be signalled, and Debian's Chromium for
the browser tests. Nothing of the cell imports this module.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.node import Node

from mira_common.node_runner import BackgroundSpinner


@contextmanager
def spun_node(name: str, num_threads: int = 2) -> Iterator[tuple[Node, threading.Thread]]:
    """(node, spin thread); on leaving, the executor shuts down, the thread is joined and the context closed.

    Its own context, so a test can tear it down without touching the session's client node.
    """
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node(name, context=context)
    spinner = BackgroundSpinner.for_node(node, num_threads, context)
    try:
        yield node, spinner.thread
    finally:
        spinner.stop()
        node.destroy_node()
        rclpy.shutdown(context=context)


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
    raise AssertionError(f"the process ended without saying {marker!r}: {''.join(seen)[-1500:]}")


def chromium_binary() -> str:
    """The real binary behind Debian's ``/usr/bin/chromium`` wrapper (Playwright needs it);
    FileNotFoundError saying how to install it when it is missing."""
    for candidate in ("/usr/lib/chromium/chromium",):
        if Path(candidate).is_file():
            return candidate
    if shutil.which("dpkg"):
        listed = subprocess.run(["dpkg", "-L", "chromium"], capture_output=True, text=True).stdout.split()
        for path in listed:
            if path.endswith("lib/chromium/chromium") and Path(path).is_file():
                return path
    raise FileNotFoundError(
        "Debian's chromium is not installed: scripts/test.sh installs it (apt-get install chromium)"
    )
