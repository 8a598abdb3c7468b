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


# A node whose exit path never returns: `pneu graph` must get its stacks into the log before it
# kills it, so that a hung node says where it hung.
STUCK_ON_EXIT_NODE = """
import sys
import time

from rclpy.node import Node

from pneu_ros.nodes.runner import run_node


class StuckOnExit(Node):
    def __init__(self):
        super().__init__("stuck_on_exit")
        self.get_logger().info("built")

    def on_process_exit(self):
        time.sleep(120)


sys.exit(run_node(StuckOnExit, []))
"""


def test_a_node_stuck_on_exit_writes_its_stacks_to_its_log_before_it_is_killed(ros, tmp_path):
    import sys

    from pneu_ros.cli.graph import exit_description
    from pneu_ros.graph import GraphProcesses, GraphSpec

    script = tmp_path / "stuck.py"
    script.write_text(STUCK_ON_EXIT_NODE)

    class StuckSpec(GraphSpec):
        def command(self, node: str) -> list[str]:
            return [sys.executable, str(script)]

    graph = GraphProcesses(StuckSpec.from_file(None, nodes=("design_node",)), tmp_path / "logs", env=ros.env).start()
    log = tmp_path / "logs" / "design_node.log"
    try:
        assert ros.spin_until(lambda: "built" in log.read_text(), timeout=60), log.read_text()
    finally:
        codes = graph.stop(timeout=2.0)
    assert codes == {"design_node": -9}
    assert exit_description(codes["design_node"]) == "signal 9 (SIGKILL)"
    # faulthandler's dump of the main thread, innermost frame first.
    tail = "\n".join(graph.log_tail("design_node"))
    assert "in on_process_exit" in tail and "in run_node" in tail, tail

