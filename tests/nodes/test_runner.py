"""pneu_ros/nodes/runner.py: the executor that keeps a node's default callback group in the spin thread."""

from __future__ import annotations

import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")  # CI turns a skip into a failure
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup  # noqa: E402

from pneu_ros.nodes.runner import InlineDefaultGroupExecutor  # noqa: E402


def _spin(executor: InlineDefaultGroupExecutor, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)


def test_the_default_group_runs_in_the_spin_thread_and_other_groups_in_the_pool(ros):
    node = rclpy.create_node("runner_test", context=ros.context)
    executor = InlineDefaultGroupExecutor(num_threads=2, context=ros.context)
    executor.add_node(node)
    default_threads: list[int] = []
    default_ticks_during_long: list[float] = []
    other_threads: list[int] = []
    long_running = threading.Event()

    def default_tick() -> None:
        default_threads.append(threading.get_ident())
        if long_running.is_set():
            default_ticks_during_long.append(time.monotonic())

    def long_callback() -> None:
        # Runs once, for 0.5 s: the default group must go on ticking meanwhile.
        if other_threads:
            return
        other_threads.append(threading.get_ident())
        long_running.set()
        time.sleep(0.5)
        long_running.clear()

    node.create_timer(0.01, default_tick)
    node.create_timer(0.02, long_callback, callback_group=MutuallyExclusiveCallbackGroup())
    spin_thread = threading.get_ident()
    try:
        _spin(executor, 1.5)
    finally:
        executor.shutdown()
        node.destroy_node()
    assert default_threads and set(default_threads) == {spin_thread}
    assert other_threads and other_threads[0] != spin_thread
    # About 50 ticks of 10 ms in the 0.5 s; a blocked spin thread would give none.
    assert len(default_ticks_during_long) >= 10, len(default_ticks_during_long)


def test_an_exception_in_a_default_group_callback_reaches_the_spin_loop(ros):
    node = rclpy.create_node("runner_raise", context=ros.context)
    executor = InlineDefaultGroupExecutor(num_threads=2, context=ros.context)
    executor.add_node(node)

    def fail() -> None:
        raise RuntimeError("callback failed")

    node.create_timer(0.01, fail)
    try:
        with pytest.raises(RuntimeError, match="callback failed"):
            _spin(executor, 2.0)
    finally:
        executor.shutdown()
        node.destroy_node()
