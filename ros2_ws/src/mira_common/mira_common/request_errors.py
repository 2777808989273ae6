"""Answering a request whose handler failed unexpectedly (a bug, not a bad request).

An exception escaping an rclpy service callback is kept in a future that the executor re-raises
only on its next wake-up: the caller waits for an answer that never comes, and the node dies
minutes later when something else wakes it. Handlers catch it instead, log the traceback and
answer ``success=false`` with this message, so the caller hears at once and the node keeps serving.
"""

from __future__ import annotations

import traceback


def unexpected_failure(logger, what: str, exc: BaseException) -> str:
    """Log ``exc`` with its traceback; return the one-line message for the response."""
    logger.error(f"{what} failed unexpectedly:\n{''.join(traceback.format_exception(exc))}")
    return f"{what} failed: {type(exc).__name__}: {exc} (a bug; the node's log has the traceback)"
