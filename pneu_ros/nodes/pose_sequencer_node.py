"""pose_sequencer_node: plays pose sequences and publishes PoseTarget on /pneu/pose_target.

Parameters: ``sequence_file`` (YAML, "" for none), ``autostart`` (bool), ``tick_period`` (s, the
longest time between two polls of the sequence; a step is polled for when it is due).
Topics: subscribes ``~/script`` (std_msgs/String, YAML or JSON) and ``/pneu/design``;
publishes ``/pneu/pose_target``. Services (std_srvs/Trigger): ``~/start``, ``~/stop``,
``~/pause``, ``~/resume``. The node's clock is used, so ``use_sim_time`` is honoured. A start
waits (answering "waiting for ...") until the clock is valid and something subscribes to
``/pneu/pose_target``: the targets are volatile, and steps published before DDS has matched a
subscriber would be lost.
"""

from __future__ import annotations

import dataclasses
import threading

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger

from pneu_msgs.msg import Design, PoseTarget

from ..actuate.sequence import PoseSequence, SequencePlayer, load_sequence, parse_sequence_text
from ..errors import InputError
from . import qos, topics
from .runner import run_node


# Shortest poll period (s): a step due sooner is polled for after this.
MIN_TICK_S = 0.0005


class PoseSequencerNode(Node):
    def __init__(self) -> None:
        super().__init__("pose_sequencer_node")
        self.declare_parameter("sequence_file", "", ParameterDescriptor(description="YAML sequence to load at start"))
        self.declare_parameter("autostart", False, ParameterDescriptor(description="start playing once loaded"))
        self.declare_parameter("tick_period", 0.05, ParameterDescriptor(
            description="longest s between polls of the sequence (a step is polled for when it is due)",
            floating_point_range=[FloatingPointRange(from_value=MIN_TICK_S, to_value=1.0)]))
        self._lock = threading.Lock()
        self._player = SequencePlayer()
        self._target_names: tuple[str, ...] = ()
        self._source: PoseSequence | None = None  # as loaded: names re-resolve against every design
        # Asked to start before the (simulated) clock was valid or before anyone subscribed to
        # the pose targets (they are volatile: published before DDS matched a subscriber, lost).
        self._start_pending = False
        self._pending_reason = ""
        self._publisher = self.create_publisher(PoseTarget, topics.POSE_TARGET, qos.COMMANDS)
        self.create_subscription(String, "~/script", self._on_script, qos.COMMANDS)
        # The answer to each ~/script: "accepted: ..." or "refused: <why>" (latched: a client that
        # subscribes after publishing still reads it).
        self._script_status = self.create_publisher(String, "~/script_status", qos.LATCHED)
        self.create_subscription(Design, topics.DESIGN, self._on_design, qos.LATCHED)
        for name in ("start", "stop", "pause", "resume"):
            self.create_service(Trigger, f"~/{name}", getattr(self, f"_srv_{name}"))
        path = self.get_parameter("sequence_file").value
        if path:
            self._load(load_sequence(path), "replace")
            if self.get_parameter("autostart").value:
                self._start()
        self._tick_period = float(self.get_parameter("tick_period").value)
        self._timer = self.create_timer(self._tick_period, self._tick)
        self._schedule()

    def _schedule(self) -> None:
        """Poll next when the next step is due or after tick_period, whichever is sooner: steps
        start on time without polling the sequence hundreds of times a second."""
        period = self._tick_period
        due = self._player.next_due()
        if due is not None:
            period = min(period, max(due - self._now(), MIN_TICK_S))
        self._timer.timer_period_ns = int(period * 1e9)
        self._timer.reset()

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _start(self) -> None:
        """Start now, or at the first tick with a valid clock (under use_sim_time before any
        /clock arrived, time 0, so that the first clock message does not look like a jump) and a
        subscriber to the pose targets (so that the first steps are not published into the void)."""
        if self._player.sequence is None:
            self._player.start(0.0)  # raises the "nothing loaded" InputError
        now = self._now()
        reason = ("/clock" if now <= 0.0 else
                  f"a subscriber of {topics.POSE_TARGET}" if self._publisher.get_subscription_count() == 0 else "")
        if reason:
            if not self._start_pending or reason != self._pending_reason:
                self.get_logger().info(f"start: waiting for {reason}")
            self._start_pending, self._pending_reason = True, reason
        else:
            self._start_pending = False
            self._player.start(now)

    def _resolve(self, sequence: PoseSequence) -> PoseSequence:
        """Names resolved against the current design; unresolvable names are logged and stay
        unresolved (those steps are skipped when due). Indices need no design."""
        if not self._target_names:
            return sequence
        try:
            return sequence.resolved(self._target_names)
        except InputError as exc:
            self.get_logger().error(str(exc))
            return sequence

    def _load(self, sequence: PoseSequence, mode: str) -> None:
        if mode == "append" and self._source is not None:
            self._source = dataclasses.replace(self._source, steps=self._source.steps + sequence.steps,
                                               loop=sequence.loop)
        else:
            self._source = sequence
        self._player.load(self._resolve(sequence), mode, now=self._now())

    def _on_design(self, msg: Design) -> None:
        with self._lock:
            self._target_names = tuple(msg.target_names)
            self.get_logger().info(f"design: targets {', '.join(self._target_names)}")
            if self._source is not None and self._player.sequence is not None:
                # A new design may order or name its targets differently: resolve the steps as given.
                resolved = self._resolve(self._source)
                self._player.sequence = dataclasses.replace(self._player.sequence, steps=resolved.steps)

    def _on_script(self, msg: String) -> None:
        with self._lock:
            try:
                sequence, mode = parse_sequence_text(msg.data, "~/script")
                if self._target_names:  # a design is known: a step it cannot play refuses the script
                    try:
                        sequence.resolved(self._target_names)
                    except InputError as exc:
                        raise InputError(f"~/script: {exc}") from None
                was_playing = self._player.state == "playing"
                self._load(sequence, mode)
                if mode == "replace" and (was_playing or self.get_parameter("autostart").value):
                    self._start()
                self.get_logger().info(f"script: {mode} with {len(sequence.steps)} step(s)")
                self._script_status.publish(String(data=f"accepted: {mode} with {len(sequence.steps)} step(s)"))
            except InputError as exc:
                self.get_logger().error(str(exc))
                self._script_status.publish(String(data=f"refused: {exc}"))
            self._schedule()

    def _tick(self) -> None:
        with self._lock:
            if self._start_pending:
                self._start()
            events = self._player.poll(self._now())
            for event in events:
                if event.step.index is None:
                    self.get_logger().error(f"step {event.step_number}: target {event.step.target!r} "
                                            "is unresolved (no design received yet); skipped")
                    continue
                msg = PoseTarget()
                msg.header.stamp = self.get_clock().now().to_msg()
                msg.index = event.step.index
                msg.target_name = event.step.target
                msg.sequence_id = event.sequence_id
                msg.step = event.step_number
                msg.hold_s = event.step.hold_s
                self._publisher.publish(msg)
            self._schedule()

    def _trigger(self, response: Trigger.Response, action) -> Trigger.Response:  # type: ignore[no-untyped-def]
        with self._lock:
            try:
                action()
                response.success = True
                response.message = f"waiting for {self._pending_reason}" if self._start_pending else self._player.state
            except InputError as exc:
                response.success, response.message = False, str(exc)
            self._schedule()
        return response

    def _srv_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        return self._trigger(response, self._start)

    def _srv_stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        def stop() -> None:
            self._start_pending = False
            self._player.stop()
        return self._trigger(response, stop)

    def _srv_pause(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        return self._trigger(response, lambda: self._player.pause(self._now()))

    def _srv_resume(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        return self._trigger(response, lambda: self._player.resume(self._now()))


def main(args: list[str] | None = None) -> int:
    return run_node(PoseSequencerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
