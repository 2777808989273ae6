"""A NeRF fit that runs in a thread of its own while the capture streams its views to it.

The caller sends the Capture goal and the FitScene goal with one ``stream_id``
(``mira_common.captured_views``); the fit's goal runs here, beside the capture. When the capture
fails, ``abandon`` cancels the fit, which waits on views that will not come. Used by the kit cycle
(the executor) and by preparing a scene to teach (the teach node). No ROS here: the goals are the
caller's callables.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable
from typing import Generic, TypeVar

R = TypeVar("R")

# How long an abandoned fit may take to end after its cancel; the NeRF node's own silence limit
# ends one whose cancel never got through.
ABANDON_FIT_S = 10.0


def new_stream_id(node_name: str) -> str:
    """A stream id no other capture has: the node's name and a random suffix."""
    return f"{node_name}-{uuid.uuid4().hex[:12]}"


class FitBesideCapture(Generic[R]):
    """``fit()`` runs the fit's goal to its result or raises; ``cancel()`` cancels that goal (it
    may be called before the goal has been sent); ``on_failure(exc)``, if given, runs in the fit's
    thread when the fit raises (to stop the capture, for example)."""

    def __init__(
        self,
        fit: Callable[[], R],
        cancel: Callable[[], None],
        on_failure: Callable[[Exception], None] | None = None,
    ) -> None:
        self._fit, self._cancel, self._on_failure = fit, cancel, on_failure
        self._result: R | None = None
        self.error: Exception | None = None  # the fit's exception, once it raised
        self._thread = threading.Thread(target=self._run, name="fit-beside-capture", daemon=True)

    def start(self) -> FitBesideCapture[R]:
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            self._result = self._fit()
        except Exception as exc:  # handed to the caller by result()
            self.error = exc
            if self._on_failure is not None:
                self._on_failure(exc)

    def abandon(self, limit_s: float = ABANDON_FIT_S) -> None:
        """The capture failed: cancel the fit, again until it ends (its goal may still be on its
        way when the first cancel goes), for at most ``limit_s``."""
        deadline = time.monotonic() + limit_s
        while self._thread.is_alive() and time.monotonic() < deadline:
            self._cancel()
            self._thread.join(0.25)

    def result(self) -> R:
        """The fit's result once it has ended; its exception if it raised."""
        self._thread.join()
        if self.error is not None:
            raise self.error
        return self._result  # type: ignore[return-value]
