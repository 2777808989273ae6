"""How a capture or a calibration run ends early: the message and its cycle failure reason."""

from __future__ import annotations

from mira_common.cycle_failure import FailureReason


class CaptureFailed(Exception):
    def __init__(self, message: str, reason: FailureReason = FailureReason.CAPTURE_FAILED) -> None:
        super().__init__(message)
        self.reason = reason
