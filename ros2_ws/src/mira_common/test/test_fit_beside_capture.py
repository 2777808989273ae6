"""The fit beside the capture: its result or its error handed over, abandoned by cancelling."""

from __future__ import annotations

import threading
import time

import pytest

from mira_common.fit_beside_capture import FitBesideCapture, new_stream_id


def test_the_fit_runs_beside_the_caller_and_hands_over_its_result():
    started, release = threading.Event(), threading.Event()

    def fit() -> str:
        started.set()
        release.wait(5.0)
        return "scene-0001"

    fitter = FitBesideCapture(fit, cancel=lambda: None).start()
    assert started.wait(5.0)  # running while the caller goes on (captures)
    release.set()
    assert fitter.result() == "scene-0001" and fitter.error is None


def test_a_failed_fit_raises_in_the_caller_after_its_own_thread_saw_it():
    seen: list[Exception] = []

    def fit() -> str:
        raise RuntimeError("the NeRF node left")

    fitter = FitBesideCapture(fit, cancel=lambda: None, on_failure=seen.append).start()
    with pytest.raises(RuntimeError, match="the NeRF node left"):
        fitter.result()
    assert [str(e) for e in seen] == ["the NeRF node left"] and isinstance(fitter.error, RuntimeError)


def test_abandoning_cancels_until_the_fit_ends():
    cancelled = threading.Event()
    cancels: list[float] = []

    def fit() -> str:
        if not cancelled.wait(5.0):
            return "not cancelled"
        raise RuntimeError("cancelled")

    def cancel() -> None:
        cancels.append(time.monotonic())
        if len(cancels) == 3:  # the first cancels went before the goal was there
            cancelled.set()

    fitter = FitBesideCapture(fit, cancel).start()
    fitter.abandon(limit_s=5.0)
    assert len(cancels) == 3
    with pytest.raises(RuntimeError, match="cancelled"):
        fitter.result()


def test_abandoning_gives_up_after_its_limit():
    stop = threading.Event()
    fitter = FitBesideCapture(lambda: stop.wait(10.0), cancel=lambda: None).start()
    t0 = time.monotonic()
    fitter.abandon(limit_s=0.6)
    assert 0.5 <= time.monotonic() - t0 < 2.0
    stop.set()
    assert fitter.result() is True


def test_stream_ids_name_the_node_and_never_repeat():
    ids = {new_stream_id("executor_node") for _ in range(100)}
    assert len(ids) == 100 and all(i.startswith("executor_node-") for i in ids)
