"""Start-up and clean shutdown shared by every node's ``main``."""

from __future__ import annotations

import faulthandler
import signal
import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import (ConditionReachedException, ExternalShutdownException, MultiThreadedExecutor,
                             ShutdownException, TimeoutException)
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ..errors import PneuError
from ..graph import STACK_DUMP_SIGNAL


# How often the spin loop returns to Python, where a SIGINT or SIGTERM is handled.
SIGNAL_POLL_S = 0.1


class InlineDefaultGroupExecutor(MultiThreadedExecutor):
    """A MultiThreadedExecutor that runs the callbacks of each node's default callback group in the
    spin thread, and only the other groups' callbacks and tasks (an action's execute callback) in
    its thread pool.

    Handing a callback to the pool costs the spin thread two more wake-ups and wait-set rebuilds,
    and the pool thread a GIL hand-over: measured on this project's 2-core machine, a
    ``use_sim_time`` pose sequencer fed /clock at 200 Hz spent 78 % of a core on that alone
    (18 % here, 8 % with a SingleThreadedExecutor), and under that load its steps were published
    up to 0.4 s late. The default group is mutually exclusive, so running it inline serializes
    nothing that was not serialized already; its callbacks must be short, as they block the
    dispatch of the other groups while they run.
    """

    def _spin_once_impl(self, timeout_sec: float | None = None,  # type: ignore[override]
                        wait_condition: Callable[[], bool] = lambda: False) -> None:
        try:
            handler, entity, node = self.wait_for_ready_callbacks(timeout_sec, None, wait_condition)
        except (ExternalShutdownException, ShutdownException, TimeoutException, ConditionReachedException):
            return
        if entity is not None and node is not None and entity.callback_group is node.default_callback_group:
            handler()
            handler.result()  # raise any exception of the callback here, as a SingleThreadedExecutor does
            return
        # As MultiThreadedExecutor does (rclpy 7 to 9).
        self._executor.submit(handler)
        self._futures.append(handler)
        for future in self._futures[:]:
            if future.done():
                self._futures.remove(future)
                future.result()


def run_node(make_node: Callable[[], Node], args: Sequence[str] | None = None, *,
             inline_default_group: bool = False) -> int:
    """Init rclpy, spin the node until SIGINT/SIGTERM or shutdown, clean up; return an exit code.

    A :class:`PneuError` or rclpy parameter error raised while the node is built (a bad or
    out-of-range parameter, an unreadable file) is reported in one line with exit code 2.
    SIGINT and SIGTERM stop the spin here rather than in rclpy's own handler, which would shut
    the context down at once: the callbacks still running finish, then ``on_process_exit`` (the
    valve driver's vent) runs while the node can still log and publish, with both signals
    ignored so that a second Ctrl-C cannot cut it short. A signal while the node is built is held
    until it is built. ``inline_default_group`` spins with :class:`InlineDefaultGroupExecutor`
    (for a node whose default-group callbacks are all short). try/finally rather than
    ``with rclpy.init()`` keeps this working on Jazzy's rclpy 7.x.
    """
    rclpy.init(args=list(args) if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    # A crash in native code (an abort in the middleware, a segfault) writes every thread's Python
    # stack to stderr, the node's log; so does STACK_DUMP_SIGNAL, which `pneu graph` sends to a
    # node that does not stop in time.
    faulthandler.enable()
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True)
    # A signal is only noted, and the spin loop below stops on it between two spins, as the bag
    # recorder does (nodes/bag_nodes.py). Raising KeyboardInterrupt from the handler stopped the
    # node wherever its main thread was, inside the executor's wait-set and work bookkeeping too.
    # The node is built first all the same: a node that configures itself (the valve driver's
    # autostart opens the link and vents) must not be interrupted half-way, or there is no node
    # left to run its exit path (measured: 1 run in about 30 of `pneu graph` stopped right after
    # the driver connected left no exit vent).
    stop_signals: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, _frame: stop_signals.append(signum))
    signal.signal(signal.SIGTERM, lambda signum, _frame: stop_signals.append(signum))
    node: Node | None = None
    try:
        try:
            node = make_node()
        except (PneuError, ParameterException) as exc:
            print(f"{sys.argv[0].rsplit('/', 1)[-1]}: error: {' '.join(str(exc).split())}", file=sys.stderr)
            return 2
        executor_type = InlineDefaultGroupExecutor if inline_default_group else MultiThreadedExecutor
        executor = executor_type(num_threads=4)
        executor.add_node(node)
        try:
            while rclpy.ok() and not stop_signals:
                executor.spin_once(timeout_sec=SIGNAL_POLL_S)
        except RCLError:
            # A shutdown from elsewhere (rclpy.shutdown) between the executor's context check and
            # its wait set surfaces as "context is not valid": the shutdown path, not a failure.
            if rclpy.ok():
                raise
        finally:
            executor.shutdown()
    except ExternalShutdownException:
        pass
    finally:
        # Shutting down: a second Ctrl-C must not interrupt the exit path (the valve driver's vent).
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            on_exit = getattr(node, "on_process_exit", None)
            if on_exit is not None:
                on_exit()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
