"""The executor every MIRA process spins: callbacks in a thread pool, each task handed over once.

rclpy 7.1's ``MultiThreadedExecutor`` yields again every task that was handed to its pool but
not started yet, submits it again and returns at once while one exists (ros2/rclpy#1452): the
spinning thread loops holding the GIL, the pool's queue fills with copies of the same task, and
the workers that run the callbacks starve. Under 100 Hz topics on two busy cores whole processes
froze for seconds (``/joint_states`` "stopped arriving" mid-move). Here a task already waiting
in the pool is never submitted again: the spinning thread waits until a worker starts one.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from rclpy.context import Context
from rclpy.executors import (
    ConditionReachedException,
    Executor,
    ExternalShutdownException,
    ShutdownException,
    TimeoutException,
)
from rclpy.task import Future, Task

# How long the spinning thread waits for a worker to start a task it was handed again before it
# looks again (a task started by then is waited for no longer): bounds its wake-ups to this rate
# while every worker is busy.
QUEUED_RECHECK_S = 0.05


class PooledExecutor(Executor):
    """Runs callbacks in ``num_threads`` pool threads (the rest as rclpy's multi-threaded executor).

    A callback's exception ends ``spin()`` in the spinning thread, as rclpy's executors do.
    Coroutine callbacks that await are resumed each time rclpy yields them again.
    """

    def __init__(self, num_threads: int = 4, *, context: Context | None = None) -> None:
        super().__init__(context=context)
        self.num_threads = num_threads
        self._pool = ThreadPoolExecutor(num_threads, thread_name_prefix="callback")
        self._queued: set[Task] = set()  # handed to the pool, not started by a worker yet
        self._started = threading.Condition()
        self._errors: list[BaseException] = []

    def _run(self, task: Task) -> None:
        with self._started:
            self._queued.discard(task)
            self._started.notify_all()
        task()
        if task.done() and task.exception() is not None:
            with self._started:
                self._errors.append(task.exception())
            self.wake()  # the spinning thread raises it

    def _raise_callback_error(self) -> None:
        with self._started:
            error = self._errors.pop(0) if self._errors else None
        if error is not None:
            raise error

    def _spin_once_impl(
        self, timeout_sec: float | None = None, wait_condition: Callable[[], bool] = lambda: False
    ) -> None:
        self._raise_callback_error()
        try:
            task, _entity, _node = self.wait_for_ready_callbacks(timeout_sec, None, wait_condition)
        except (ShutdownException, ExternalShutdownException, TimeoutException, ConditionReachedException):
            return
        with self._started:
            if task in self._queued:
                self._started.wait_for(lambda: task not in self._queued, QUEUED_RECHECK_S)
                return
            self._queued.add(task)
        try:
            self._pool.submit(self._run, task)
        except RuntimeError:  # the pool is shut down: so is the executor
            with self._started:
                self._queued.discard(task)

    def spin_once(self, timeout_sec: float | None = None) -> None:
        self._spin_once_impl(timeout_sec)

    def spin_once_until_future_complete(self, future: Future, timeout_sec: float | None = None) -> None:
        future.add_done_callback(lambda _future: self.wake())
        self._spin_once_impl(timeout_sec, future.done)

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """Stop spinning; tasks still queued are dropped, running callbacks end on their own."""
        done = super().shutdown(timeout_sec)
        self._pool.shutdown(wait=False, cancel_futures=True)
        with self._started:
            for task in self._queued:
                task.cancel()  # closes its coroutine, which would warn that it was never awaited
            self._queued.clear()
        return done
