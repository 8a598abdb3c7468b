"""pose_sequencer_node: plays pose sequences and publishes PoseTarget on /pneu/pose_target.

Parameters: ``sequence_file`` (YAML, "" for none), ``autostart`` (bool), ``tick_period`` (s, the
longest time between two polls of the sequence; a step is polled for when it is due).
Topics: subscribes ``~/script`` (std_msgs/String, YAML or JSON) and ``/pneu/design``;
publishes ``/pneu/pose_target``. Services (std_srvs/Trigger): ``~/start``, ``~/stop``,
``~/pause``, ``~/resume``. The node's clock is used, so ``use_sim_time`` is honoured. A start
waits (answering "waiting for ...") until the clock is valid and something subscribes to
``/pneu/pose_target``: the targets are volatile, and steps published before DDS has matched a
subscriber would be lost.

Action ``~/play_sequence`` (pneu_msgs/action/PlaySequence), after nav2's FollowWaypoints: the
goal is a sequence as YAML/JSON text or a file path (exactly one), parsed and checked against
the design as ``~/script`` and ``sequence_file`` are. Feedback at each step and every
:data:`FEEDBACK_PERIOD_S`: state, step, target, time left (s). A cancel stops the playback
before it is acknowledged. A new valid goal preempts the one playing (as nav2's action servers
do), which ends aborted with outcome PREEMPTED, as it does when a replacing ``~/script`` or
``~/stop`` takes over; a ``mode: append`` script extends it. A bad goal is accepted and aborted at
once with the parser's one-line reason (a ROS 2 goal rejection carries no reason) and leaves the
playback alone.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from typing import Any

from action_msgs.msg import GoalStatus
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.action import ActionServer, CancelResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger

from pneu_msgs.action import PlaySequence
from pneu_msgs.msg import Design, PoseTarget

from ..actuate.sequence import PoseSequence, SequencePlayer, StepEvent, load_sequence, parse_sequence_text
from ..errors import InputError
from . import qos, topics
from .parameters import read_only
from .runner import run_node


# Shortest poll period (s): a step due sooner is polled for after this.
MIN_TICK_S = 0.0005
# Longest time (s) between two feedback messages of a ~/play_sequence goal (one is sent at each
# step too); also how soon a goal notices that the node is shutting down.
FEEDBACK_PERIOD_S = 0.2
# How long (s) a cancelled goal waits for rclpy to move it to CANCELING, which rclpy does right
# after the cancel callback returns: only a CANCELING goal may end as CANCELED.
CANCELING_WAIT_S = 5.0

Outcome = PlaySequence.Result


@dataclasses.dataclass(eq=False)
class _Goal:
    """A ~/play_sequence goal. Changed under the node's lock; ``wake`` tells its execute loop."""

    handle: Any  # rclpy.action.server.ServerGoalHandle
    wake: threading.Event = dataclasses.field(default_factory=threading.Event)
    sequence_id: int = 0  # the player's id of this goal's sequence (PoseTarget.sequence_id)
    outcome: int = Outcome.UNKNOWN  # set once, when the goal ends
    message: str = ""
    steps_published: int = 0
    steps_skipped: int = 0  # due steps whose target name no design has resolved
    last: StepEvent | None = None  # the target being held


class PoseSequencerNode(Node):
    def __init__(self) -> None:
        super().__init__("pose_sequencer_node")
        # sequence_file and tick_period are read once (later sequences come through ~/script or
        # ~/play_sequence); autostart is read at each replacing script.
        self.declare_parameter("sequence_file", "", read_only(
            "YAML sequence to load at start; later ones come through ~/script or ~/play_sequence"))
        self.declare_parameter("autostart", False, ParameterDescriptor(
            description="start playing once loaded (at start, and after each replacing ~/script)"))
        self.declare_parameter("tick_period", 0.05, read_only(
            "longest s between polls of the sequence (a step is polled for when it is due)",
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
        self._goals: dict[bytes, _Goal] = {}  # goals not yet ended, by goal id
        self._goal: _Goal | None = None  # the goal that owns the playback
        # Reentrant: a goal's execute callback runs as long as its sequence and must not block a
        # preempting goal or a cancel (the timer and services keep the default group).
        self._action = ActionServer(self, PlaySequence, "~/play_sequence", execute_callback=self._execute_goal,
                                    handle_accepted_callback=self._on_goal_accepted, cancel_callback=self._on_cancel,
                                    callback_group=ReentrantCallbackGroup())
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

    def _check_against_design(self, sequence: PoseSequence, source: str) -> None:
        """Once a design is known, a step it cannot play refuses the sequence (InputError naming
        ``source``); before, names stay unresolved until a design arrives."""
        if self._target_names:
            try:
                sequence.resolved(self._target_names)
            except InputError as exc:
                raise InputError(f"{source}: {exc}") from None

    def _on_script(self, msg: String) -> None:
        with self._lock:
            try:
                sequence, mode = parse_sequence_text(msg.data, "~/script")
                self._check_against_design(sequence, "~/script")
                was_playing = self._player.state == "playing"
                self._load(sequence, mode)
                if mode == "replace" and self._goal is not None:
                    self._end_goal(self._goal, Outcome.PREEMPTED, "preempted: a ~/script replaced the sequence")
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
            goal = self._goal
            for event in events:
                if event.step.index is None:
                    self.get_logger().error(f"step {event.step_number}: target {event.step.target!r} "
                                            "is unresolved (no design received yet); skipped")
                    if goal is not None:
                        goal.steps_skipped += 1
                    continue
                msg = PoseTarget()
                msg.header.stamp = self.get_clock().now().to_msg()
                msg.index = event.step.index
                msg.target_name = event.step.target
                msg.sequence_id = event.sequence_id
                msg.step = event.step_number
                msg.hold_s = event.step.hold_s
                self._publisher.publish(msg)
                if goal is not None:
                    goal.steps_published += 1
                    goal.last = event
                    goal.wake.set()
            if goal is not None and self._player.state == "finished":
                skipped = f", {goal.steps_skipped} step(s) skipped (unresolved target)" if goal.steps_skipped else ""
                self._end_goal(goal, Outcome.COMPLETED,
                               f"completed: {goal.steps_published} target(s) published{skipped}")
            self._schedule()

    def _trigger(self, response: Trigger.Response, action: Callable[[], object]) -> Trigger.Response:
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
            self._stop_playback()
            if self._goal is not None:
                self._end_goal(self._goal, Outcome.PREEMPTED, "preempted: stopped by ~/stop")
        return self._trigger(response, stop)

    def _srv_pause(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        return self._trigger(response, lambda: self._player.pause(self._now()))

    def _srv_resume(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        return self._trigger(response, lambda: self._player.resume(self._now()))

    # ~/play_sequence. _stop_playback, _end_goal and _fill_feedback_locked expect self._lock held.

    def _stop_playback(self) -> None:
        self._start_pending = False
        self._player.stop()

    def _end_goal(self, goal: _Goal, outcome: int, message: str) -> None:
        """End ``goal`` (its execute loop reports it); the first outcome set stands."""
        if goal.outcome == Outcome.UNKNOWN:
            goal.outcome, goal.message = outcome, message
        if self._goal is goal:
            self._goal = None
        goal.wake.set()

    def _on_goal_accepted(self, handle: Any) -> None:
        """Every goal is accepted (a rejection carries no reason) and known before it executes."""
        with self._lock:
            self._goals.setdefault(bytes(handle.goal_id.uuid), _Goal(handle))
        handle.execute()

    def _goal_sequence(self, request: PlaySequence.Goal) -> PoseSequence:
        """The goal's sequence, parsed and checked as ``~/script`` (text) or ``sequence_file`` (a
        path) would be; InputError with the same one-line reason otherwise."""
        text, path = request.sequence, request.sequence_file
        if bool(text.strip()) == bool(path.strip()):
            raise InputError("goal: give exactly one of sequence (YAML or JSON text) and sequence_file (a path); "
                             + ("both are set" if text.strip() else "both are empty"))
        if text.strip():
            source = "goal.sequence"
            sequence, mode = parse_sequence_text(text, source)
            if mode == "append":
                raise InputError(f"{source}: mode 'append' is for ~/script; a goal replaces the sequence")
        else:
            source = path
            sequence = load_sequence(path)
        self._check_against_design(sequence, source)
        return sequence

    def _on_cancel(self, handle: Any) -> CancelResponse:
        """Stop the playback before the cancel is acknowledged, so that no target of the goal is
        published after the client hears that it was accepted."""
        key = bytes(handle.goal_id.uuid)
        with self._lock:
            goal = self._goals.get(key)
            if goal is None and handle.status == GoalStatus.STATUS_ACCEPTED:
                goal = self._goals.setdefault(key, _Goal(handle))  # cancelled before _on_goal_accepted ran
            if goal is None or goal.outcome != Outcome.UNKNOWN:
                return CancelResponse.REJECT  # it has ended, and its result is on the way
            if self._goal is goal:
                self._stop_playback()
                self._schedule()
            self._end_goal(goal, Outcome.CANCELLED, f"cancelled after {goal.steps_published} target(s)")
        self.get_logger().info(f"play_sequence: {goal.message}")
        return CancelResponse.ACCEPT

    def _execute_goal(self, handle: Any) -> PlaySequence.Result:
        with self._lock:
            goal = self._goals.setdefault(bytes(handle.goal_id.uuid), _Goal(handle))
        try:
            sequence = self._goal_sequence(handle.request)
        except InputError as exc:
            message = " ".join(str(exc).split())
            self.get_logger().error(f"play_sequence: {message}")
            with self._lock:
                self._end_goal(goal, Outcome.FAILED, message)
        else:
            with self._lock:
                if goal.outcome == Outcome.UNKNOWN:  # not cancelled while it was parsed
                    if self._goal is not None:
                        self._end_goal(self._goal, Outcome.PREEMPTED, "preempted by a new goal")
                    self._load(sequence, "replace")
                    goal.sequence_id = self._player.sequence_id
                    self._goal = goal
                    self._start()
                    self._schedule()
            self.get_logger().info(f"play_sequence: {len(sequence.steps)} step(s)"
                                   f"{', looping' if sequence.loop else ''}")
        self._follow_goal(goal)
        result = PlaySequence.Result(outcome=goal.outcome, message=goal.message,
                                     steps_published=goal.steps_published)
        if goal.outcome == Outcome.COMPLETED:
            handle.succeed()
        elif goal.outcome == Outcome.CANCELLED and handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        with self._lock:  # only now: until the goal is terminal, a cancel must find it (and be refused)
            self._goals.pop(bytes(handle.goal_id.uuid), None)
        if goal.outcome != Outcome.CANCELLED:
            self.get_logger().info(f"play_sequence: {goal.message}")
        return result

    def _follow_goal(self, goal: _Goal) -> None:
        """Send feedback until the goal ends (the timer, a cancel, a preemption or the shutdown ends it)."""
        feedback = PlaySequence.Feedback()
        cancel_deadline = None
        while True:
            with self._lock:
                if goal.outcome == Outcome.UNKNOWN and not self._spinning():
                    if self._goal is goal:
                        self._stop_playback()
                    self._end_goal(goal, Outcome.FAILED, "the node shut down")
                if goal.outcome == Outcome.UNKNOWN:
                    self._fill_feedback_locked(goal, feedback)
            if goal.outcome == Outcome.CANCELLED and not goal.handle.is_cancel_requested:
                cancel_deadline = cancel_deadline or time.monotonic() + CANCELING_WAIT_S
                if time.monotonic() < cancel_deadline:
                    time.sleep(0.005)
                    continue
            if goal.outcome != Outcome.UNKNOWN:
                return
            goal.handle.publish_feedback(feedback)
            goal.wake.wait(FEEDBACK_PERIOD_S)
            goal.wake.clear()

    def _fill_feedback_locked(self, goal: _Goal, feedback: PlaySequence.Feedback) -> None:
        feedback.state = f"waiting for {self._pending_reason}" if self._start_pending else self._player.state
        feedback.step = goal.last.step_number if goal.last is not None else -1
        feedback.step_count = len(self._player.sequence.steps) if self._player.sequence is not None else 0
        index = goal.last.step.index if goal.last is not None else None
        feedback.target_index = index if index is not None else -1
        feedback.target_name = goal.last.step.target if goal.last is not None else ""
        feedback.time_left = self._player.time_left(self._now())
        feedback.sequence_id = goal.sequence_id

    def _spinning(self) -> bool:
        """False once the executor shuts down (it drops its nodes first, then waits for the running
        callbacks): a goal waiting for a looping sequence would otherwise hold up the exit."""
        executor = self.executor
        return self.context.ok() and executor is not None and self in executor.get_nodes()


def main(args: list[str] | None = None) -> int:
    # The step timer, /clock (under use_sim_time, often hundreds of messages a second), the
    # services and ~/script are all short and share the default group: run them in the spin thread.
    return run_node(PoseSequencerNode, args, inline_default_group=True)


if __name__ == "__main__":
    raise SystemExit(main())
