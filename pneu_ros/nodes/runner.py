"""Start-up and clean shutdown shared by every node's ``main``."""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node

from ..errors import PneuError


def run_node(make_node: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Init rclpy, spin the node until SIGINT/SIGTERM or shutdown, clean up; return an exit code.

    A :class:`PneuError` or rclpy parameter error raised while the node is built (a bad or
    out-of-range parameter, an unreadable file) is reported in one line with exit code 2.
    ``on_process_exit`` (the valve driver's vent) runs with SIGINT and SIGTERM ignored, so a
    second Ctrl-C cannot cut it short. try/finally rather than ``with rclpy.init()``
    keeps this working on Jazzy's rclpy 7.x.
    """
    rclpy.init(args=list(args) if args is not None else sys.argv)
    node: Node | None = None
    try:
        try:
            node = make_node()
        except (PneuError, ParameterException) as exc:
            print(f"{sys.argv[0].rsplit('/', 1)[-1]}: error: {' '.join(str(exc).split())}", file=sys.stderr)
            return 2
        executor = MultiThreadedExecutor(num_threads=4)
        executor.add_node(node)
        try:
            executor.spin()
        except RCLError:
            # A shutdown (SIGINT/SIGTERM) between the executor's context check and its wait set
            # surfaces as "context is not valid": that is the shutdown path, not a failure.
            if rclpy.ok():
                raise
            raise ExternalShutdownException() from None
        finally:
            executor.shutdown()
    except (KeyboardInterrupt, ExternalShutdownException):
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
