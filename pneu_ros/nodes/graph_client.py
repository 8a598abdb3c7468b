"""A small client of a running pneu graph: wait for readiness, call its services, collect what
it publishes. Used by ``pneu demo`` and the integration tests."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import rclpy
from rclpy._rclpy_pybind11 import InvalidHandle, RCLError
from rclpy.client import Client
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from pneu_msgs.msg import PredictedSurface, ValveCommand, ValveState

from ..errors import PneuError
from . import qos, topics


class GraphClient:
    """Owns an rclpy context and one node spinning in a background thread.

    ``listen`` subscribes to the valve states, valve commands and predicted surfaces and keeps
    every message (for a demo or a test); a long-lived client that only publishes the clock or
    calls services passes False, so that it does not accumulate them. ``namespace`` is the
    graph's (``pneu graph --namespace``): the client's relative names resolve in it, as the
    nodes' do.
    """

    def __init__(self, name: str = "pneu_graph_client", domain_id: int | None = None, listen: bool = True,
                 namespace: str = "") -> None:
        self.context = rclpy.Context()
        # No rclpy signal handlers: the caller (pneu graph, a test) owns Ctrl-C, and handlers
        # installed for a non-default context would outlive close().
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(name, context=self.context, namespace=namespace or None)
        self.valve_states: list[ValveState] = []
        self.commands: list[ValveCommand] = []
        self.surfaces: list[PredictedSurface] = []
        self._lock = threading.Lock()
        self._timers: list[Timer] = []
        if listen:
            self.node.create_subscription(ValveState, topics.VALVE_STATE, self._keep(self.valve_states), qos.STATE)
            self.node.create_subscription(ValveCommand, topics.VALVE_COMMANDS, self._keep(self.commands),
                                          qos.COMMANDS)
            self.node.create_subscription(PredictedSurface, topics.PREDICTED_SURFACE, self._keep(self.surfaces),
                                          qos.STATE)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _keep(self, store: list[object]) -> Callable[[object], None]:
        def callback(msg: object) -> None:
            with self._lock:
                store.append(msg)
        return callback

    def _spin(self) -> None:
        try:
            self._executor.spin()
        except ExternalShutdownException:
            pass
        except RCLError:
            # close() shut the context down between the executor's check and its wait set.
            if self.context.ok():
                raise

    def publish_clock(self, now_s: Callable[[], float], period_s: float = 0.005) -> None:
        """Publish ``now_s()`` (s) on /clock every ``period_s`` s of wall time, so that nodes with
        ``use_sim_time`` follow that clock (the firmware simulator's, which falls behind the wall
        clock on a loaded machine)."""
        publisher = self.node.create_publisher(Clock, topics.CLOCK, 10)

        def publish() -> None:
            ns = int(round(now_s() * 1e9))
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
            try:
                publisher.publish(msg)
            except InvalidHandle:
                # close() shut the context down while this callback ran.
                if self.context.ok():
                    raise

        self._timers.append(self.node.create_timer(period_s, publish))

    def wait_until(self, predicate: Callable[[], bool], timeout: float, what: str,
                   check: Callable[[], None] | None = None) -> None:
        """Poll ``predicate`` (under the message lock) until it holds; ``check`` is called on every
        poll too, so that a node process that died raises its own error instead of a timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if check is not None:
                check()
            with self._lock:
                if predicate():
                    return
            time.sleep(0.05)
        raise PneuError(f"graph: timed out after {timeout:.0f} s waiting for {what}")

    def wait_for_driver_ready(self, timeout: float = 120.0, check: Callable[[], None] | None = None) -> None:
        """The valve driver reports estimated pressures once it has a design and V(p) curves."""
        self.wait_until(lambda: any(len(s.estimated_pressure) > 0 for s in self.valve_states), timeout,
                        "the valve driver to have a design and V(p) curves", check=check)

    def call_trigger(self, service: str, timeout: float = 10.0) -> str:
        client: Client[Trigger.Request, Trigger.Response] = self.node.create_client(Trigger, service)
        if not client.wait_for_service(timeout_sec=timeout):
            raise PneuError(f"graph: service {service} is not available")
        # Discovery matches the request path first; a response sent before the response path is
        # matched is dropped by the middleware ("failed to send response"), so let it match.
        time.sleep(qos.SERVICE_SETTLE_S)
        future = client.call_async(Trigger.Request())
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                raise PneuError(f"graph: {service} did not answer within {timeout:.0f} s")
            time.sleep(0.02)
        response = future.result()
        if response is None:
            raise PneuError(f"graph: {service} gave no response")
        if not response.success:
            raise PneuError(f"graph: {service} refused: {response.message}")
        return response.message

    def close(self) -> None:
        for timer in self._timers:
            timer.cancel()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=5.0)
        self._executor.shutdown(timeout_sec=5.0)
        self.node.destroy_node()
