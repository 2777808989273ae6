"""The lifecycle every MIRA node shares: init, spin in a thread-pool executor, clean shutdown.

Long work (actions, services that call other services) runs in executor threads while
subscriptions keep flowing, so every node spins a ``PooledExecutor`` (rclpy's own
``MultiThreadedExecutor`` freezes processes on this rclpy; ``mira_common.pooled_executor``).
"""

from __future__ import annotations

import atexit
import faulthandler
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

import rclpy
from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from mira_common.dds_profiles import use_cell_dds_profiles
from mira_common.pooled_executor import PooledExecutor

STOP_POLL_S = 0.2  # how often the main thread looks for a stop request while the node spins
STOP_WORK_WAIT_S = 3.0  # how long a node's stop_work() waits for its cancelled work to end
# rclpy sends a goal's result from the executor after the execute callback returns, and
# Fast DDS needs a moment to deliver it: a node stopped sooner loses it and its client waits.
RESULT_SEND_S = 0.5


def wait_for_goal_to_end(busy: threading.Lock) -> bool:
    """``stop_work``'s wait for a cancelled goal: until ``busy`` (held while a goal executes) is
    free, at most ``STOP_WORK_WAIT_S``, then ``RESULT_SEND_S`` for its result to reach the client.
    False when the goal did not end in time."""
    if not busy.acquire(timeout=STOP_WORK_WAIT_S):
        return False
    busy.release()
    time.sleep(RESULT_SEND_S)
    return True


def spin_until_shutdown(executor: Executor) -> None:
    """``executor.spin()`` that survives entities destroyed while it waits.

    rclpy's executor can pick up a subscription (or its QoS event) that another thread is
    destroying at that instant and raise ``InvalidHandle`` out of ``spin()`` (ros2/rclpy#1142,
    #1206); the node would then stop answering anything. The wait is simply redone: the
    destroyed entity is gone from the next wait set.
    """
    while True:
        try:
            executor.spin()  # returns on shutdown
            return
        except InvalidHandle:
            if not executor.context.ok():
                return


class StopOnSignal:
    """SIGINT and SIGTERM, turned into a request to stop that the main thread polls for.

    rclpy's own handlers shut the context down from inside the signal, wherever the main
    thread is. Measured here on a node spinning in the main thread: of 77 SIGTERMs, 13 ended
    in ``RCLError`` (a wait set built on a context shut down half-way) and 3 hung in a wait
    that nothing woke; of 40 SIGINTs, 8 left the interpreter waiting at exit for an idle
    thread-pool worker (``KeyboardInterrupt`` raised in the middle of the executor's
    bookkeeping). Here, while the node spins (its executor in a thread of its own, the main
    thread only polling), the handler just sets a flag (no lock: a handler that waits for a
    lock the interrupted thread holds never returns), and the node is stopped in order.
    Before the node spins it raises ``KeyboardInterrupt``, so a slow start is cut short. A
    further signal once the node's work is stopped (the robot told to stop) ends the process
    at once (exit 130); one before that is held back. Whatever hangs, a watchdog started by the
    first signal ends the process after ``WATCHDOG_S``, printing where every thread was.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)
    WATCHDOG_S = 30.0

    def __init__(self) -> None:
        self.requested = False  # by a signal, or by the executor ending on its own
        self.spinning = False
        self.work_stopped = False  # the node's stop_work() is done: a second signal may end it now
        self.signals = 0
        for sig in self.SIGNALS:
            signal.signal(sig, self._handle)

    def request(self) -> None:
        self.requested = True

    def _handle(self, _signum: int, _frame: FrameType | None) -> None:
        self.signals += 1
        if self.signals > 1:
            if self.work_stopped:
                os._exit(130)  # the operator insists; cleanup is what is hanging
            return  # not before the robot has been told to stop
        faulthandler.dump_traceback_later(self.WATCHDOG_S, exit=True)
        self.requested = True
        if not self.spinning:
            raise KeyboardInterrupt


def run_node(make_node: Callable[[], Node], args: list[str] | None = None, num_threads: int = 4) -> None:
    """Create the node, spin it until SIGINT, SIGTERM or shutdown, then stop it in order: the
    node's ``stop_work()`` (if it has one) while it still spins, so that work in flight can end
    (a cycle stops the robot), then the executor, the node's ``close()`` (if any) and the node.
    Exits 1 if the executor died of an exception (its traceback is on stderr), 2 if the node
    refused to start (a ValueError while it was made: the reason on stderr). The signal
    handlers stay installed until the process ends (run_node is a process's main)."""
    use_cell_dds_profiles()
    stop = StopOnSignal()
    node = spinner = None
    refused = False
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        try:
            node = make_node()
        except ValueError as exc:  # a parameter it cannot work with (a device that is not there, ...)
            print(f"{os.path.basename(sys.argv[0])}: cannot start: {exc}", file=sys.stderr, flush=True)
            refused = True
            return
        executor = PooledExecutor(num_threads)
        executor.add_node(node)
        stop.spinning = True
        spinner = BackgroundSpinner(executor, on_exit=stop.request)  # shutdown from elsewhere, too
        while not stop.requested:
            spinner.thread.join(STOP_POLL_S)
    except KeyboardInterrupt:
        pass
    finally:
        try:
            if node is not None and spinner is not None and callable(getattr(node, "stop_work", None)):
                node.stop_work()
        except Exception as exc:  # the rest of the cleanup must still run
            node.get_logger().error(f"stop_work failed: {exc!r}")
        finally:
            stop.work_stopped = True
        if spinner is not None:
            spinner.stop()
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        if refused:
            sys.exit(2)
    if spinner is not None and spinner.error is not None:
        sys.exit(1)


class BackgroundSpinner:
    """An executor spinning in a thread of its own, stopped and joined by ``stop()``.

    The thread must be joined before the interpreter exits: a daemon thread still inside
    rclpy's wait is killed while it waits for the GIL, and the process aborts with
    "terminate called without an active exception" (exit -6) after all its work is done.
    An early return that skips ``stop()`` is covered too: it also runs at interpreter exit,
    before daemon threads are killed. ``error`` keeps what the executor died of, if it did
    (a callback's exception comes out of rclpy's ``spin()``).
    """

    def __init__(self, executor: Executor, on_exit: Callable[[], None] | None = None) -> None:
        self.executor = executor
        self.error: BaseException | None = None
        self._on_exit = on_exit
        self.thread = threading.Thread(target=self._spin, name="spin", daemon=True)
        self.thread.start()
        atexit.register(self.stop)

    def _spin(self) -> None:
        try:
            spin_until_shutdown(self.executor)
        except BaseException as exc:
            self.error = exc
            raise  # threading's excepthook prints it
        finally:
            if self._on_exit is not None:
                self._on_exit()

    @classmethod
    def for_node(cls, node: Node, num_threads: int = 4, context: Context | None = None) -> BackgroundSpinner:
        """``node`` in a ``PooledExecutor`` of its own (of ``context``; default: the global one), spinning."""
        executor = PooledExecutor(num_threads, context=context)
        executor.add_node(node)
        return cls(executor)

    def stop(self, timeout_s: float = 5.0) -> bool:
        """Shut the executor down and wait for its thread; False if it is still running.

        rclpy 7.1's ``Executor.shutdown`` does not wait for callbacks still running (its check
        reads the flag it has just set): those end on their own, in the executor's pool.
        """
        self.executor.shutdown(timeout_sec=timeout_s)
        self.thread.join(timeout_s)
        if self.thread.is_alive():
            return False
        atexit.unregister(self.stop)  # only now: an interrupted stop() is redone at exit
        return True


@contextmanager
def node_in_background(
    make_node: Callable[[], Node], args: list[str] | None = None, num_threads: int = 3
) -> Iterator[Node]:
    """For command-line clients: the node spins in a background executor while the caller makes
    blocking calls from its own thread; everything is released on leaving the block.

    SIGINT and SIGTERM both raise ``KeyboardInterrupt`` in the caller's thread, and nothing else:
    rclpy's handlers would also shut the context down under the caller, whose next call then died
    of ``RCLError`` (on every SIGTERM to a client publishing in a loop).
    """
    use_cell_dds_profiles()
    previous_sigterm = signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        node = make_node()
        spinner = BackgroundSpinner.for_node(node, num_threads)
        try:
            yield node
        finally:
            spinner.stop()
            node.destroy_node()
    finally:
        if rclpy.ok():
            rclpy.shutdown()
        signal.signal(signal.SIGTERM, previous_sigterm)


# How long an action server whose goals or results are large (a capture set, about 28 MB) keeps
# a finished goal for its caller: rclpy keeps it 15 minutes, goal request and result alike.
FINISHED_GOAL_KEPT_S = 60


def finish_goal(goal_handle, succeeded: bool) -> None:
    """Report an action goal's end: canceled if a cancel was asked for, else succeeded or aborted."""
    if goal_handle.is_cancel_requested:
        goal_handle.canceled()
    elif succeeded:
        goal_handle.succeed()
    else:
        goal_handle.abort()
