"""Fixtures for tests that run real nodes over real DDS, each test on a ROS domain of its own."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from pneu_ros.config import load_design_config
from pneu_ros.design.pipeline import read_design_inputs, run_design_pipeline
from pneu_ros.design.scenes import make_scene, write_scene_surfaces

rclpy = pytest.importorskip("rclpy")  # CI turns a skip into a failure
from rclpy.node import Node  # noqa: E402
from ros_domains import worker_domains  # noqa: E402
from fast_design import FAST_DESIGN_OVERRIDES as FAST  # noqa: E402
from pneu_ros.nodes.qos import SERVICE_SETTLE_S  # noqa: E402  (needs rclpy)

VENV_BIN = Path(sys.executable).parent
# The last of this worker's domains is the demo test's (tests/cli/test_demo.py); the rest cycle.
_domains = itertools.cycle(worker_domains()[:-1])


class RosHarness:
    """One ROS domain: an in-process rclpy context plus node processes started from console scripts."""

    def __init__(self, domain_id: int, tmp_path: Path) -> None:
        self.domain_id = domain_id
        self.tmp_path = tmp_path
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1")
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.processes: list[tuple[subprocess.Popen[bytes], Path]] = []
        self.nodes: list[Node] = []

    def node(self, name: str) -> Node:
        node = rclpy.create_node(name, context=self.context)
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def start(self, executable: str, *arguments: str,
              parameters: dict[str, Any] | None = None) -> subprocess.Popen[bytes]:
        """Start a console script as a process with ``arguments``, and ``-p name:=value`` parameters."""
        args = [str(VENV_BIN / executable), *arguments]
        if parameters:
            args.append("--ros-args")
            for key, value in parameters.items():
                args += ["-p", f"{key}:={_ros_value(value)}"]
        log = self.tmp_path / f"{executable}.{len(self.processes)}.log"
        proc = subprocess.Popen(args, env=self.env, stdout=log.open("wb"), stderr=subprocess.STDOUT)
        self.processes.append((proc, log))
        return proc

    def call(self, client: Any, request: Any, timeout: float = 20.0) -> Any:
        """Call a service once it is discovered and return its response (fails on a timeout).

        A client sees the service as soon as its request path is matched; the response path is
        matched separately, and a response sent before that is dropped by the middleware ("failed
        to send response"). Spinning a moment after discovery lets it match first.
        """
        self.discover(client.service_is_ready, f"service {client.srv_name}", timeout)
        future = client.call_async(request)
        assert self.spin_until(future.done, timeout=timeout), f"service {client.srv_name} did not answer"
        return future.result()

    def discover(self, ready: Callable[[], bool], what: str, timeout: float = 20.0) -> None:
        """Spin until ``ready()`` (a service or action server is discovered), then a moment more so
        that the response path matches too (see :meth:`call`)."""
        assert self.spin_until(ready, timeout=timeout), f"{what} not found"
        self.spin_until(lambda: False, timeout=SERVICE_SETTLE_S)

    def spin_until(self, predicate: Callable[[], bool], timeout: float = 20.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return predicate()

    def log_of(self, proc: subprocess.Popen[bytes]) -> str:
        for p, log in self.processes:
            if p is proc:
                return log.read_text(errors="replace")
        raise KeyError(proc)

    def stop(self, proc: subprocess.Popen[bytes], timeout: float = 10.0) -> int:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return proc.returncode

    def close(self) -> None:
        for proc, _ in self.processes:
            self.stop(proc)
        for node in self.nodes:
            node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)


def _ros_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


@pytest.fixture
def ros(tmp_path: Path) -> Iterator[RosHarness]:
    harness = RosHarness(next(_domains), tmp_path)
    try:
        yield harness
    finally:
        harness.close()


# A real design bundle for the node tests: the real pipeline on a coarse scene made by code, with a
# coarse frame and one optimizer iteration (the nodes' plumbing is tested, not the optimum).
@pytest.fixture(scope="session")
def scene_files(tmp_path_factory):
    scene = make_scene("cylinder-stretch", coarse=True)
    rest, (target,) = write_scene_surfaces(scene, tmp_path_factory.mktemp("scene"))
    return rest, target


@pytest.fixture(scope="session")
def bundle_dir(scene_files, tmp_path_factory):
    rest, faces, targets, names = read_design_inputs(scene_files[0], [scene_files[1]])
    out = tmp_path_factory.mktemp("design") / "bundle"
    run_design_pipeline(rest, faces, targets, names, out, load_design_config(overrides=FAST), quiet=True)
    return out
