"""Pose sequences: which target to take, for how long, in which order.

A sequence is YAML or JSON::

    name: wave            # optional
    loop: true            # optional, default false
    steps:
      - target: target_0  # a target name, an index (``index: 0``), or ``rest``
        hold: 1.5         # s
      - {index: 1, hold: 0.5}

A script published to the sequencer's ``~/script`` topic has the same form plus
``mode: replace|append`` (default ``replace``).

:class:`SequencePlayer` is a clock-agnostic state machine: the caller passes ``now`` (s) from
whatever clock it uses (a ROS clock with ``use_sim_time`` in the node), and :meth:`poll`
returns every step that became due since the last call, in order, so that a slow caller
never loses or reorders steps.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence as SequenceABC
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

REST_INDEX = -1
"""Target index of the rest pose: vent every chamber."""
MAX_NAME_LENGTH = 256


@dataclasses.dataclass(frozen=True)
class Step:
    """One pose of a sequence. ``index`` is None until the name is resolved against a design."""

    target: str
    index: int | None
    hold_s: float


@dataclasses.dataclass(frozen=True)
class PoseSequence:
    steps: tuple[Step, ...]
    loop: bool = False
    name: str = ""

    def resolved(self, target_names: SequenceABC[str]) -> PoseSequence:
        """A copy whose every step has an index, from ``target_names``; unknown names fail."""
        steps = []
        for number, step in enumerate(self.steps):
            if step.index is not None:
                if step.index != REST_INDEX and not 0 <= step.index < len(target_names):
                    raise InputError(f"sequence step {number}: index {step.index} is not a target "
                                     f"(the design has {len(target_names)})")
                name = "rest" if step.index == REST_INDEX else target_names[step.index]
                steps.append(dataclasses.replace(step, target=name))
            elif step.target == "rest":
                steps.append(dataclasses.replace(step, index=REST_INDEX))
            elif step.target in target_names:
                steps.append(dataclasses.replace(step, index=list(target_names).index(step.target)))
            else:
                raise InputError(f"sequence step {number}: target {step.target!r} is not one of "
                                 f"{', '.join(target_names) or 'the design targets (none loaded)'}")
        return dataclasses.replace(self, steps=tuple(steps))


def parse_sequence(data: Mapping[str, Any], source: str = "sequence") -> tuple[PoseSequence, str]:
    """Build a sequence from a parsed mapping. Returns the sequence and the mode (replace/append)."""
    if not isinstance(data, Mapping):
        raise InputError(f"{source}: expected a mapping with 'steps', got {type(data).__name__}")
    unknown = set(data) - {"name", "loop", "steps", "mode"}
    if unknown:
        raise InputError(f"{source}: unknown key(s) {', '.join(sorted(unknown))}")
    mode = data.get("mode", "replace")
    if mode not in ("replace", "append"):
        raise InputError(f"{source}: mode must be 'replace' or 'append', got {mode!r}")
    raw_steps = data.get("steps")
    if not isinstance(raw_steps, list) or not raw_steps:
        raise InputError(f"{source}: 'steps' must be a non-empty list")
    steps = []
    for number, raw in enumerate(raw_steps):
        where = f"{source}: step {number}"
        if not isinstance(raw, Mapping):
            raise InputError(f"{where}: expected a mapping, got {raw!r}")
        extra = set(raw) - {"target", "index", "hold"}
        if extra:
            raise InputError(f"{where}: unknown key(s) {', '.join(sorted(extra))}")
        hold = raw.get("hold", 1.0)
        if isinstance(hold, bool) or not isinstance(hold, (int, float)) or not math.isfinite(hold) or hold < 0:
            raise InputError(f"{where}: hold must be a number of seconds >= 0, got {hold!r}")
        if "index" in raw:
            index = raw["index"]
            if isinstance(index, bool) or not isinstance(index, int) or index < REST_INDEX:
                raise InputError(f"{where}: index must be an integer >= -1, got {index!r}")
            steps.append(Step(target=str(raw.get("target", "")), index=index, hold_s=float(hold)))
        elif "target" in raw:
            target = raw["target"]
            if isinstance(target, int) and not isinstance(target, bool):
                steps.append(Step(target="", index=target, hold_s=float(hold)))
            elif isinstance(target, str) and target:
                steps.append(Step(target=target, index=REST_INDEX if target == "rest" else None,
                                  hold_s=float(hold)))
            else:
                raise InputError(f"{where}: target must be a name or an index, got {target!r}")
        else:
            raise InputError(f"{where}: needs 'target' or 'index'")
    name = data.get("name", "")
    if not isinstance(name, str) or len(name) > MAX_NAME_LENGTH:
        raise InputError(f"{source}: name must be a string of at most {MAX_NAME_LENGTH} characters")
    loop = data.get("loop", False)
    if not isinstance(loop, bool):
        raise InputError(f"{source}: loop must be true or false, got {loop!r}")
    if loop and sum(step.hold_s for step in steps) <= 0:
        raise InputError(f"{source}: a looping sequence needs a total hold time > 0")
    return PoseSequence(steps=tuple(steps), loop=loop, name=name), mode


def parse_sequence_text(text: str, source: str = "script") -> tuple[PoseSequence, str]:
    """Parse a YAML or JSON script (JSON is YAML; a JSON error message is clearer, so try it first),
    within the size, nesting and alias bounds of :func:`pneu_ros.config.parse_bounded`."""
    from ..config import parse_bounded

    return parse_sequence(parse_bounded(text, source, json_first=True), source)


def load_sequence(path: str | Path) -> PoseSequence:
    from ..config import read_text_bounded

    sequence, _ = parse_sequence_text(read_text_bounded(path), str(path))
    return sequence


def check_sequence_against_bundle(sequence_path: str | Path, bundle_dir: str | Path) -> PoseSequence:
    """The sequence of ``sequence_path`` resolved against the design bundle in ``bundle_dir``.

    What ``pneu graph`` checks before it starts any node: the sequence parses, every step names
    one of the design's targets (or rest), and the design's pressures are finite numbers.
    Raises InputError naming the file otherwise.
    """
    from ..optimize.bundle import load_design_bundle

    sequence = load_sequence(sequence_path)
    bundle = load_design_bundle(bundle_dir)
    for name, pressures in zip(bundle.target_names, bundle.pressures, strict=True):
        if not np.all(np.isfinite(pressures)):
            raise InputError(f"{Path(bundle_dir) / 'design.json'}: the pressures of target {name!r} are not finite")
    try:
        return sequence.resolved(bundle.target_names)
    except InputError as exc:
        raise InputError(f"{sequence_path}: {exc}") from None


@dataclasses.dataclass(frozen=True)
class StepEvent:
    """A step that became due: publish it at ``time`` (s, on the caller's clock)."""

    time: float
    step_number: int
    step: Step
    sequence_id: int


class SequencePlayer:
    """Plays a :class:`PoseSequence` on a caller-supplied clock. Not thread-safe."""

    def __init__(self, max_lag_s: float = 1.0) -> None:
        # A clock that jumps (a bag played with --clock, a simulator reset) or a poll that comes
        # late by more than this re-bases the schedule instead of firing the whole backlog at once.
        self.max_lag_s = max_lag_s
        self.sequence: PoseSequence | None = None
        self.sequence_id = 0
        self.state = "idle"  # idle | playing | paused | finished
        self._position = 0  # index into the steps of the next step due
        self._step_count = 0  # steps emitted since start, over loops
        self._next_time = 0.0
        self._paused_at = 0.0

    def load(self, sequence: PoseSequence, mode: str = "replace", now: float | None = None) -> None:
        """Replace the sequence (stops playback) or append to it (playback goes on; a finished
        sequence resumes with the appended steps from ``now``, keeping their holds)."""
        if mode == "append" and self.sequence is not None:
            self.sequence = dataclasses.replace(
                self.sequence, steps=self.sequence.steps + sequence.steps, loop=sequence.loop)
            if self.state == "finished":
                self.state = "playing"
                if now is not None:
                    self._next_time = max(self._next_time, now)
            return
        self.sequence = sequence
        self.sequence_id += 1
        self.state = "idle"
        self._position = 0
        self._step_count = 0

    def start(self, now: float) -> None:
        if self.sequence is None:
            raise InputError("sequence: nothing loaded; set the sequence_file parameter or publish a script")
        self.state = "playing"
        self._position = 0
        self._step_count = 0
        self._next_time = now

    def stop(self) -> None:
        self.state = "idle"
        self._position = 0

    def pause(self, now: float) -> None:
        if self.state == "playing":
            self.state = "paused"
            self._paused_at = now

    def resume(self, now: float) -> None:
        if self.state == "paused":
            self._next_time += now - self._paused_at
            self.state = "playing"

    def next_due(self) -> float | None:
        """When the next step is due (on the caller's clock, s), or None unless playing."""
        return self._next_time if self.state == "playing" and self.sequence is not None else None

    def time_left(self, now: float) -> float:
        """Seconds (on the caller's clock) until the sequence ends, for a looping one until its
        current pass ends: the rest of the hold being run plus the holds of the steps not yet due.
        The whole sequence before a start, 0 once finished; a pause holds it still."""
        if self.sequence is None or self.state == "finished":
            return 0.0
        steps = self.sequence.steps
        if self.state == "idle":
            return sum(step.hold_s for step in steps)
        reference = self._paused_at if self.state == "paused" else now
        return max(self._next_time - reference, 0.0) + sum(step.hold_s for step in steps[self._position:])

    def poll(self, now: float) -> list[StepEvent]:
        """Every step due at or before ``now`` since the last poll, in order."""
        events: list[StepEvent] = []
        if self.state != "playing" or self.sequence is None:
            return events
        steps = self.sequence.steps
        if now - self._next_time > self.max_lag_s:
            self._next_time = now
        while self._next_time <= now:
            if self._position >= len(steps):
                if not self.sequence.loop:
                    self.state = "finished"
                    break
                self._position = 0
            step = steps[self._position]
            events.append(StepEvent(self._next_time, self._step_count, step, self.sequence_id))
            self._next_time += step.hold_s
            self._position += 1
            self._step_count += 1
            if step.hold_s == 0 and self._position >= len(steps) and self.sequence.loop:
                break  # a loop of zero-length steps would never end
        return events
