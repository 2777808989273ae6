"""The views of one capture as they land, so that a fit can start before the capture ends.

The capture's side calls ``add`` once per view, then ``finish`` (or ``fail`` with the reason);
the fit's side waits for views it has not taken yet. Thread-safe: the two sides run in different
threads (in the NeRF node, a topic callback and the fit goal).
"""

from __future__ import annotations

import threading
import time

import numpy as np

from mira_common.camera import CameraIntrinsics
from mira_common.capture_set import CaptureSet


class CaptureAbandoned(RuntimeError):
    """The capture a streamed fit waits on failed, was stopped, or went silent."""


class ViewStream:
    def __init__(self, expected_views: int = 0) -> None:
        self.expected_views = expected_views  # 0: not known
        self._cond = threading.Condition()
        self._images: list[np.ndarray] = []
        self._poses: list[np.ndarray] = []
        self._joints: list[np.ndarray] = []
        self._stamps: list[float] = []
        self._intrinsics: CameraIntrinsics | None = None
        self._complete = False
        self._failure: str | None = None

    @classmethod
    def of(cls, capture_set: CaptureSet) -> ViewStream:
        """A stream whose views have all landed: a fit of it is a fit of ``capture_set``."""
        stream = cls(len(capture_set))
        for i in range(len(capture_set)):
            stream.add(
                capture_set.images[i],
                capture_set.T_base_camera[i],
                capture_set.intrinsics,
                capture_set.joint_positions[i],
                float(capture_set.stamps_s[i]),
            )
        stream.finish()
        return stream

    def add(
        self,
        image: np.ndarray,
        T_base_camera: np.ndarray,
        intrinsics: CameraIntrinsics,
        joint_positions: np.ndarray | None = None,
        stamp_s: float = float("nan"),
    ) -> None:
        """One view; ValueError (and the stream fails) if it cannot join the others."""
        joints = np.zeros((0, 6)) if joint_positions is None else np.asarray(joint_positions)[None]
        one = CaptureSet([image], np.asarray(T_base_camera)[None], intrinsics, joints, np.array([stamp_s]))
        with self._cond:
            if self._complete:
                raise ValueError("the capture already ended")
            try:
                one.validate()
                if self._intrinsics is not None and intrinsics != self._intrinsics:
                    raise ValueError(f"view {len(self._images)}: intrinsics differ from the first view's")
            except ValueError as exc:
                self._failure = self._failure or str(exc)
                self._cond.notify_all()
                raise
            self._intrinsics = intrinsics
            self._images.append(one.images[0])
            self._poses.append(one.T_base_camera[0])
            self._joints.append(one.joint_positions[0])
            self._stamps.append(float(one.stamps_s[0]))
            self._cond.notify_all()

    def finish(self) -> None:
        with self._cond:
            if not self._images:
                self._failure = self._failure or "the capture ended with no views"
            self._complete = True
            self._cond.notify_all()

    def fail(self, reason: str) -> None:
        with self._cond:
            self._failure = self._failure or reason
            self._complete = True
            self._cond.notify_all()

    @property
    def complete(self) -> bool:
        with self._cond:
            return self._complete and self._failure is None

    def __len__(self) -> int:
        with self._cond:
            return len(self._images)

    def check(self) -> None:
        """CaptureAbandoned if the stream failed (also after it was complete: a cancelled fit)."""
        with self._cond:
            if self._failure is not None:
                raise CaptureAbandoned(self._failure)

    def views_after(self, taken: int, wait_s: float = 0.0) -> tuple[CaptureSet | None, bool]:
        """(the views after the first ``taken``, None if none came within ``wait_s``; whether the
        capture is complete). Raises CaptureAbandoned if the capture failed."""
        deadline = time.monotonic() + wait_s
        with self._cond:
            while self._failure is None and len(self._images) <= taken and not self._complete:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._cond.wait(remaining)
            if self._failure is not None:
                raise CaptureAbandoned(self._failure)
            if len(self._images) <= taken:
                return None, self._complete
            new = CaptureSet(
                self._images[taken:],
                np.array(self._poses[taken:]),
                self._intrinsics,
                np.array(self._joints[taken:]),
                np.array(self._stamps[taken:]),
            )
            return new, self._complete

    def capture_set(self) -> CaptureSet:
        """Every view landed so far, as one capture set."""
        with self._cond:
            if not self._images:
                raise ValueError("capture set is empty")
            return CaptureSet(
                list(self._images),
                np.array(self._poses),
                self._intrinsics,
                np.array(self._joints),
                np.array(self._stamps),
            )
