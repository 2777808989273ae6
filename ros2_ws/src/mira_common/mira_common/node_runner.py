"""The lifecycle every MIRA node shares: init, spin in a multi-threaded executor, clean shutdown.

Long work (actions, services that call other services) runs in executor threads while
subscriptions keep flowing, so every node spins a ``MultiThreadedExecutor``.
"""

from __future__ import annotations

import atexit
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import rclpy
from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from mira_common.dds_profiles import use_cell_dds_profiles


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
    """SIGINT and SIGTERM, turned into a request to stop that the main thread waits for.

    rclpy's own handlers shut the context down from inside the signal, wherever the main
    thread is. Measured here on a node spinning in the main thread: of 77 SIGTERMs, 13 ended
    in ``RCLError`` (a wait set built on a context shut down half-way) and 3 hung in a wait
    that nothing woke; of 40 SIGINTs, 8 left the interpreter waiting at exit for an idle
    thread-pool worker (``KeyboardInterrupt`` raised in the middle of the executor's
    bookkeeping). Here the handler only sets an event while the node spins (its executor
    runs in a thread of its own, the main thread just waits), and the executor is shut down
    in order afterwards.
    Before the node spins, and for a second signal, it raises ``KeyboardInterrupt`` as
    Python would: a slow start is cut short and a second Ctrl-C still forces the exit.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested = threading.Event()
        self.spinning = False
        self._previous = {sig: signal.signal(sig, self._handle) for sig in self.SIGNALS}

    def _handle(self, signum: int, _frame) -> None:
        if not self.spinning or self.requested.is_set():
            raise KeyboardInterrupt
        self.requested.set()

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def run_node(make_node: Callable[[], Node], args: list[str] | None = None, num_threads: int = 4) -> None:
    """Create the node, spin it until SIGINT, SIGTERM or shutdown, then release it (``close()``
    if it has one)."""
    use_cell_dds_profiles()
    stop = StopOnSignal()
    node = None
    spinner = None
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        node = make_node()
        executor = MultiThreadedExecutor(num_threads=num_threads)
        executor.add_node(node)
        stop.spinning = True
        spinner = BackgroundSpinner(executor, on_exit=stop.requested.set)  # shutdown from elsewhere, too
        stop.requested.wait()
    except KeyboardInterrupt:
        pass
    finally:
        stop.spinning = False
        if spinner is not None:
            spinner.stop()
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        stop.restore()


class BackgroundSpinner:
    """An executor spinning in a thread of its own, stopped and joined by ``stop()``.

    The thread must be joined before the interpreter exits: a daemon thread still inside
    rclpy's wait is killed while it waits for the GIL, and the process aborts with
    "terminate called without an active exception" (exit -6) after all its work is done.
    An early return that skips ``stop()`` is covered too: it also runs at interpreter exit,
    before daemon threads are killed.
    """

    def __init__(self, executor: Executor, on_exit: Callable[[], None] | None = None) -> None:
        self.executor = executor
        self._on_exit = on_exit
        self.thread = threading.Thread(target=self._spin, name="spin", daemon=True)
        self.thread.start()
        atexit.register(self.stop)

    def _spin(self) -> None:
        try:
            spin_until_shutdown(self.executor)
        finally:
            if self._on_exit is not None:
                self._on_exit()

    @classmethod
    def for_node(cls, node: Node, num_threads: int = 4, context: Context | None = None) -> BackgroundSpinner:
        """``node`` in a ``MultiThreadedExecutor`` of its own (of ``context``; default: the global one), spinning."""
        executor = MultiThreadedExecutor(num_threads=num_threads, context=context)
        executor.add_node(node)
        return cls(executor)

    def stop(self, timeout_s: float = 5.0) -> bool:
        """Shut the executor down and wait for its thread; False if it is still running."""
        atexit.unregister(self.stop)
        self.executor.shutdown(timeout_sec=timeout_s)
        self.thread.join(timeout_s)
        return not self.thread.is_alive()


@contextmanager
def node_in_background(
    make_node: Callable[[], Node], args: list[str] | None = None, num_threads: int = 3
) -> Iterator[Node]:
    """For command-line clients: the node spins in a background executor while the caller makes
    blocking calls from its own thread; everything is released on leaving the block.

    SIGINT and SIGTERM both raise ``KeyboardInterrupt`` in the caller's thread, and nothing else:
    rclpy's handlers would also shut the context down under the caller, whose next call then died
    of ``RCLError`` (every SIGTERM to a client publishing in a loop, 6 of 6).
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


def finish_goal(goal_handle, succeeded: bool) -> None:
    """Report an action goal's end: canceled if a cancel was asked for, else succeeded or aborted."""
    if goal_handle.is_cancel_requested:
        goal_handle.canceled()
    elif succeeded:
        goal_handle.succeed()
    else:
        goal_handle.abort()
