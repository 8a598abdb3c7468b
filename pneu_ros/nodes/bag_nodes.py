"""Bag recorder and player nodes: serialized CDR in and out, through :mod:`pneu_ros.bags`."""

from __future__ import annotations

import importlib
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.exceptions import InvalidTopicNameException
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.validate_topic_name import validate_topic_name
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosgraph_msgs.msg import Clock

from ..bags import BagMessage, BagWriter
from ..errors import InputError
from . import qos, topics

# How often the recorder looks for its topics' publishers (s).
DISCOVERY_PERIOD_S = 0.05
# The longest the recorder waits in the middleware before it looks at its stop request again (s).
STOP_POLL_S = 0.05
# The longest the recorder goes on writing messages already received once asked to stop (s).
DRAIN_S = 0.5


def message_class(msgtype: str) -> type:
    """The rclpy message class of ``pkg/msg/Name``."""
    package, kind, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ImportError, AttributeError):
        raise InputError(f"message type {msgtype}: not importable here") from None


def qos_for_topic(topic: str, transient_local: bool = False) -> QoSProfile:
    """The profile for a topic whose bag holds no QoS (bags recorded before they were stored)."""
    return qos.LATCHED if transient_local or topic.endswith("/design") else qos.COMMANDS


def _time(duration: Duration) -> QosTime:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return QosTime(sec, nsec)


def bag_qos(profile: QoSProfile) -> Qos:
    """An rclpy QoS profile as rosbag2 metadata stores it (rosbags' :class:`Qos`)."""
    return Qos(history=QosHistory(int(profile.history)), depth=int(profile.depth),
               reliability=QosReliability(int(profile.reliability)), durability=QosDurability(int(profile.durability)),
               deadline=_time(profile.deadline), lifespan=_time(profile.lifespan),
               liveliness=QosLiveliness(int(profile.liveliness)),
               liveliness_lease_duration=_time(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def replay_qos(topic: str, offered: Sequence[Qos]) -> QoSProfile:
    """What a replay offers on ``topic``: the recorded publishers' QoS, as rosbag2's player does
    (transient local if any publisher was, reliable unless all were best effort), else
    :func:`qos_for_topic`. Discovery does not carry a publisher's history depth (a recording
    holds UNKNOWN and 0, as rosbag2's does), so the depth is the recorded one where there is
    one and the topic's own otherwise."""
    fallback = qos_for_topic(topic)
    if not offered:
        return fallback
    transient = any(q.durability == QosDurability.TRANSIENT_LOCAL for q in offered)
    reliable = any(q.reliability == QosReliability.RELIABLE for q in offered)
    keep_all = any(q.history == QosHistory.KEEP_ALL for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST,
        depth=max(q.depth for q in offered) or fallback.depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
        liveliness=LivelinessPolicy.AUTOMATIC)


def check_topic_names(names: list[str]) -> None:
    """InputError in one line for the first name that is no valid ROS topic name (before any output)."""
    for name in names:
        try:
            validate_topic_name(name)
        except InvalidTopicNameException as exc:
            reason = str(exc).splitlines()[0].removeprefix("Invalid topic name: ").rstrip(":")
            raise InputError(f"topic {name!r}: {reason}") from None


class BagRecorder(Node):
    """Subscribes to ``topics`` as their publishers appear and writes every message raw.

    Its callbacks write to ``writer`` unguarded: spin it in one thread only (as
    :func:`record_topics` does, in the thread that closes the writer)."""

    def __init__(self, topics: Sequence[str], writer: BagWriter, context: Context | None = None) -> None:
        super().__init__("pneu_bag_recorder", context=context)
        self._writer = writer
        # Fully qualified, as discovery reports them and as rosbag2 stores them: a relative name
        # (pneu_ros.nodes.topics) is taken in the recorder's namespace, the root one by default.
        self._pending = {self._resolved(topic) for topic in topics}
        self.create_timer(DISCOVERY_PERIOD_S, self._discover)
        self._discover()

    def _resolved(self, topic: str) -> str:
        try:
            return self.resolve_topic_name(topic)
        except RuntimeError as exc:  # rclpy's RCLError: the name is not a valid topic name
            reason = str(exc).split(": ", 1)[-1].split(", at ", 1)[0]
            raise InputError(f"topic {topic!r}: {reason}") from None

    @property
    def subscribed(self) -> bool:
        return not self._pending

    def _discover(self) -> None:
        if not self._pending:
            return
        types = dict(self.get_topic_names_and_types())
        for topic in sorted(self._pending):
            if topic not in types:
                continue
            msgtype = types[topic][0]
            self._pending.discard(topic)
            try:
                cls = message_class(msgtype)
                self._writer.check_type(msgtype)
            except InputError as exc:
                # One unrecordable topic must not stop the others from being recorded.
                self.get_logger().error(f"not recording {topic}: {exc}")
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            latched = any(info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for info in publishers)
            offered = tuple(bag_qos(info.qos_profile) for info in publishers)
            self.create_subscription(cls, topic,
                                     lambda data, t=topic, m=msgtype, o=offered: self._on_message(t, m, data, o),
                                     qos_for_topic(topic, latched), raw=True)
            self.get_logger().info(f"recording {topic} [{msgtype}]")

    def _on_message(self, topic: str, msgtype: str, data: bytes, offered: Sequence[Qos]) -> None:
        self._writer.write(topic, msgtype, self.get_clock().now().nanoseconds, data, offered)


class BagPlayer(Node):
    """Publishes a bag's messages on the bag's timing, scaled by ``1 / rate``."""

    def __init__(self, messages: Sequence[BagMessage], rate: float = 1.0, clock_rate: float | None = None) -> None:
        super().__init__("pneu_bag_player")
        if not rate > 0:
            raise InputError(f"--rate: must be > 0, got {rate}")
        self._messages = list(messages)
        self._rate = rate
        # Per topic; Any: the message classes are looked up by type name at run time.
        self._topic_publishers: dict[str, Publisher[Any]] = {}
        for message in self._messages:
            if message.topic not in self._topic_publishers:
                self._topic_publishers[message.topic] = self.create_publisher(
                    message_class(message.msgtype), message.topic, replay_qos(message.topic, message.qos))
        # /clock (bag time) at a fixed rate, as rosbag2's player does, and at every message.
        self._clock_publisher = self.create_publisher(Clock, topics.CLOCK, 10) if clock_rate else None
        self._clock_period = 1.0 / clock_rate if clock_rate else None
        self.published = 0

    def wait_for_subscribers(self, timeout: float) -> bool:
        """Block until every topic has a subscriber, or ``timeout`` s pass."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in self._topic_publishers.values()):
                return True
            time.sleep(0.02)
        return False

    def wait_for_acknowledgments(self, timeout: float) -> bool:
        """Wait until reliable subscribers acknowledged everything published (or ``timeout`` s)."""
        return all(p.wait_for_all_acked(Duration(seconds=timeout)) for p in self._topic_publishers.values())

    def play(self, stop: threading.Event | None = None) -> int:
        """Publish everything (blocking); returns the count published."""
        if not self._messages:
            return 0
        start_bag = self._messages[0].timestamp
        start_wall = time.monotonic()
        next_clock = start_wall
        for message in self._messages:
            due = start_wall + (message.timestamp - start_bag) * 1e-9 / self._rate
            while (delay := due - (now := time.monotonic())) > 0:
                if self._clock_period is not None and now >= next_clock:
                    self._publish_clock(start_bag + int((now - start_wall) * self._rate * 1e9))
                    next_clock = max(next_clock + self._clock_period, now)
                wait = min(delay, 0.05, max(next_clock - now, 0.0) if self._clock_period is not None else 0.05)
                if stop is not None and stop.wait(wait):
                    return self.published
                if stop is None:
                    time.sleep(wait)
            if self._clock_publisher is not None:
                self._publish_clock(message.timestamp)
            self._topic_publishers[message.topic].publish(message.data)
            self.published += 1
        return self.published


    def _publish_clock(self, nanoseconds: int) -> None:
        assert self._clock_publisher is not None
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(nanoseconds, 1_000_000_000)
        self._clock_publisher.publish(clock)


class _BackgroundSpin:
    """Spin one node in a thread; ``close`` shuts rclpy down, joins the thread, then destroys the node
    (in that order: destroying a node under a running wait set aborts the process)."""

    def __init__(self, node: Node) -> None:
        from rclpy.executors import SingleThreadedExecutor

        self.node = node
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass  # SIGINT/SIGTERM or close(): the caller finishes up

    def close(self) -> None:
        import rclpy

        rclpy.try_shutdown()
        self.thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()


def record_topics(topics: Sequence[str], writer: BagWriter, duration: float | None = None,
                  count: int | None = None, stop: Callable[[], bool] = lambda: False) -> None:
    """Record ``topics`` into ``writer`` until ``stop()`` is true, ``duration`` seconds pass or
    ``count`` messages are written; the caller closes ``writer``.

    ``stop`` is the caller's stop request (``pneu bag record``: a SIGINT or SIGTERM flag). It is
    checked between the start-up steps and at least every :data:`STOP_POLL_S` while recording.
    rclpy's own signal handlers are left out: they shut the context down from a thread of
    their own at any moment, and Python's SIGINT handler raises KeyboardInterrupt wherever the
    main thread is, so a signal during start-up or shutdown left half-built state behind. The
    node is spun here, in the calling thread, so that no thread is still in a wait set or a
    callback when the node, the context and the writer are closed.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    if stop():
        return
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        if stop():
            return
        node = BagRecorder(topics, writer, context=context)
        executor = SingleThreadedExecutor(context=context)
        try:
            executor.add_node(node)
            end = time.monotonic() + duration if duration is not None else float("inf")
            while not stop() and (count is None or writer.count < count):
                remaining = end - time.monotonic()
                if remaining <= 0:
                    break
                executor.spin_once(timeout_sec=min(STOP_POLL_S, remaining))
            if stop():
                _drain(executor, writer)
        finally:
            executor.shutdown()
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def _drain(executor: Executor, writer: BagWriter) -> None:
    """Write what the middleware already delivered, as rosbag2's recorder does on Ctrl-C: until
    a few rounds in a row write nothing (one round may run the discovery timer instead), for at
    most :data:`DRAIN_S`."""
    end = time.monotonic() + DRAIN_S
    idle = 0
    while idle < 3 and time.monotonic() < end:
        written = writer.count
        executor.spin_once(timeout_sec=0)
        idle = idle + 1 if writer.count == written else 0


def play_messages(messages: Sequence[BagMessage], rate: float = 1.0, clock_rate: float | None = None,
                  wait_subscribers: float = 0.0) -> tuple[int, bool]:
    """Publish ``messages`` on their recorded timing; returns (messages played, every topic had a
    subscriber before playing)."""
    import rclpy

    rclpy.init()
    node = BagPlayer(messages, rate=rate, clock_rate=clock_rate)
    spinner = _BackgroundSpin(node)
    all_subscribed = True
    try:
        if wait_subscribers > 0:
            all_subscribed = node.wait_for_subscribers(wait_subscribers)
        played = node.play()
        # Let reliable transports deliver the last samples before the publishers go away.
        node.wait_for_acknowledgments(2.0)
    except KeyboardInterrupt:
        played = node.published
    finally:
        spinner.close()
    return played, all_subscribed
