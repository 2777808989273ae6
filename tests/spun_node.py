"""A node of its own rclpy context, spun by the shared spin loop on a background thread."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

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
