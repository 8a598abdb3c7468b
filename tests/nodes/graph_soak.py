"""A soak of the node graph against the firmware in simavr: every sequence step must reach the valves.

Shared by ``tests/nodes/test_graph_soak.py`` (50 steps) and
``benchmarks/bench_graph_soak.py`` (10,000 steps; issue 21.7).

design_node (a synthetic one-chamber bundle) → pose_sequencer_node (a long sequence, on the
firmware's clock) → valve_driver_node → the firmware on a pty. Each step is traced three ways:

1. the PoseTarget the sequencer published (its step number and its stamp on the simulated clock);
2. the ValveCommand the driver published for it;
3. the valve pin that opened for it in simavr's pin log (simulated clock).

The sequence alternates the design's target and rest, so that every step switches the chamber
from one valve to the other and opens a valve of its own: an inflation after a rest that had
not emptied the chamber, then the exhaust of the rest. Every ``block`` steps the rest is held past
``full_vent_ms``: the firmware budgets the inflation time between two full vents
(``inflate_budget_ms``, 10 s) and refuses a pulse beyond it, so a sequence without full vents
would be refused by design, not lose steps by a defect.

A pin edge belongs to the last step stamped at or before it (the sequencer's stamp comes from
/clock, which trails the firmware's clock, so causality keeps the edge after it). Commands carry
no step number: they are aligned with the published targets by target index, a longest common
subsequence (banded), so that a lost step and a duplicated command are told apart by count.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

# A rest held this much past full_vent_ms (s, simulated clock) is a full vent whatever the
# latencies: the firmware re-zeroes the inflate budget then.
FULL_VENT_MARGIN_S = 0.25
# Steps per block of the sequence: its last step is a full vent. 50 inflations of at most ~0.1 s
# each stay well inside the 10 s inflate budget.
BLOCK_STEPS = 100
# How far (steps) the command alignment may drift from the diagonal: more lost or extra commands
# than this in a row are counted, but not told apart.
ALIGNMENT_BAND = 100
# The soak gives up once no target and no command has arrived for this long (s, wall clock): the
# longest hold, a full vent of 1.75 s on the firmware's clock, takes about 7 s at the 0.26x speed
# simavr ran at on the shared machine under a load average of 11.
STALL_S = 60.0
# Pulse duration tolerance on the simulated clock (ms): millis() ticks in 1.024 ms steps.
PULSE_TOLERANCE_MS = 1.1
INFLATE, EXHAUST = 1, 2  # ValveCommand.INFLATE / EXHAUST (no pneu_msgs import here)


@dataclasses.dataclass(frozen=True)
class Target:
    """A PoseTarget as the harness received it: step number, target index (-1 rest), stamp (ms, sim),
    and when the harness received it (s, wall clock, time.time())."""

    step: int
    index: int
    stamp_ms: float
    received_s: float = 0.0


@dataclasses.dataclass(frozen=True)
class Command:
    """A ValveCommand: target index, per chamber action (0 hold, 1 inflate, 2 exhaust) and ms, and
    its stamp (s, the driver's wall clock: taken once the device acknowledged the frame)."""

    target_index: int
    actions: tuple[int, ...]
    durations_ms: tuple[float, ...]
    stamp_s: float = 0.0


@dataclasses.dataclass(frozen=True)
class Edge:
    """A valve opening in the pin log: chamber, kind (1 inflate, 2 exhaust), open and close (ms, sim)."""

    chamber: int
    kind: int
    open_ms: float
    close_ms: float


@dataclasses.dataclass
class SoakReport:
    """Per-step tracing of a soak. Step numbers are the sequencer's (0..steps-1)."""

    steps: int
    published: int = 0  # distinct steps 0..steps-1 the harness received from the sequencer
    commanded: int = 0  # published steps with a valve command aligned to them
    pulses_seen: int = 0  # steps whose valve opened in the pin log (in the step's window)
    lost: list[int] = dataclasses.field(default_factory=list)  # steps missing at any of the three
    not_published: list[int] = dataclasses.field(default_factory=list)
    not_commanded: list[int] = dataclasses.field(default_factory=list)
    no_pulse: list[int] = dataclasses.field(default_factory=list)
    duplicate_targets: int = 0  # a step number received twice
    duplicate_commands: int = 0  # commands aligned to no published step
    reordered: int = 0  # targets received out of step order
    # Openings that fit no step: a watchdog vent, a pulse longer (or, not replaced, shorter) than commanded.
    stray_edges: int = 0
    max_latency_ms: float = 0.0  # stamp to valve opening, simulated clock
    wall_s: float = 0.0  # from the start call to the last step's valve command
    load_before: tuple[float, float, float] = (0.0, 0.0, 0.0)
    load_after: tuple[float, float, float] = (0.0, 0.0, 0.0)
    driver_complaints: list[str] = dataclasses.field(default_factory=list)  # the driver's log lines about targets

    @property
    def duplicates(self) -> int:
        return self.duplicate_targets + self.duplicate_commands

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.wall_s if self.wall_s > 0 else 0.0


def soak_sequence(target: str, n_steps: int, hold_s: float, full_vent_ms: int,
                  block: int = BLOCK_STEPS) -> dict[str, Any]:
    """``n_steps`` steps alternating ``target`` and rest, each held ``hold_s`` s, but every
    ``block``-th step (a rest) held past the full vent (see the module docstring)."""
    if block % 2:
        raise ValueError(f"block: {block} steps would end a block on the target, not on a rest")
    steps = []
    for number in range(n_steps):
        if number % 2 == 0:
            steps.append({"target": target, "hold": hold_s})
        else:
            full = (number + 1) % block == 0
            steps.append({"target": "rest", "hold": full_vent_ms / 1000.0 + FULL_VENT_MARGIN_S if full else hold_s})
    return {"name": "soak", "loop": False, "steps": steps}


def align(n: int, m: int, compatible: Callable[[int, int], bool], band: int = ALIGNMENT_BAND) -> list[int | None]:
    """For each of ``n`` items, the position of its partner among ``m`` others or None: the largest
    order-keeping matching of pairs that are ``compatible(i, j)`` (a longest common subsequence),
    searched within ``band`` of the diagonal (shifted by the difference in length). Ties go to a
    match, so that unmatched items stay where the trouble was instead of drifting to an end."""
    shift = m - n
    lo = min(0, shift) - band
    hi = max(0, shift) + band
    width = hi - lo + 1
    # score[i][d]: LCS of targets[:i] and commands[:i + lo + d]; -1 outside the table.
    score = [[-1] * width for _ in range(n + 1)]
    move = [bytearray(width) for _ in range(n + 1)]  # 1 match, 2 skip target, 3 skip command
    for d in range(width):
        j = lo + d
        if 0 <= j <= m:
            score[0][d] = 0
            move[0][d] = 3 if j > 0 else 0
    for i in range(1, n + 1):
        row, previous, moves = score[i], score[i - 1], move[i]
        for d in range(width):
            j = i + lo + d
            if j < 0 or j > m:
                continue
            best, how = -1, 0
            # skip target i-1: from (i-1, j), which sits at d+1 in the previous row
            if d + 1 < width and previous[d + 1] >= 0:
                best, how = previous[d + 1], 2
            # skip command j-1: from (i, j-1), d-1 in this row
            if d > 0 and row[d - 1] > best:
                best, how = row[d - 1], 3
            # match: from (i-1, j-1), d in the previous row
            if j > 0 and previous[d] >= 0 and previous[d] + 1 >= best and compatible(i - 1, j - 1):
                best, how = previous[d] + 1, 1
            row[d], moves[d] = best, how
    matched: list[int | None] = [None] * n
    i, j = n, m
    if not lo <= j - i <= hi:
        return matched
    while i > 0 or j > 0:
        d = j - i - lo
        how = move[i][d] if 0 <= d < width else 0
        if how == 1:
            matched[i - 1] = j - 1
            i, j = i - 1, j - 1
        elif how == 2:
            i -= 1
        elif how == 3:
            j -= 1
        else:
            break
    return matched


def pin_edges(events: Sequence[Any], n_chambers: int) -> list[Edge]:
    """Every valve opening of the first ``n_chambers`` chambers in a pin log, in time order."""
    from pneu_ros.actuate.simulator import open_intervals

    edges = []
    for chamber in range(n_chambers):
        for kind, name in ((INFLATE, "inflate"), (EXHAUST, "exhaust")):
            edges += [Edge(chamber, kind, a, b) for a, b in open_intervals(list(events), f"c{chamber}_{name}")]
    return sorted(edges, key=lambda e: e.open_ms)


def analyse(n_steps: int, targets: Sequence[Target], commands: Sequence[Command], edges: Sequence[Edge],
            n_chambers: int = 1, interlock_gap_ms: float = 20.0) -> SoakReport:
    """Trace each of steps 0..n_steps-1 from the published target to its command and its pulse.

    ``interlock_gap_ms`` is the longest a valve may wait to open after the other one (or itself)
    closed: max(switch_gap_ms, min_off_ms)."""
    report = SoakReport(steps=n_steps)
    received = [t for t in targets if 0 <= t.step < n_steps]
    seen: dict[int, Target] = {}
    last_step = -1
    for target in received:
        if target.step in seen:
            report.duplicate_targets += 1
            continue
        if target.step < last_step:
            report.reordered += 1
        last_step = max(last_step, target.step)
        seen[target.step] = target
    report.published = len(seen)
    report.not_published = [s for s in range(n_steps) if s not in seen]
    # Commands of steps past n_steps (a looping sequence, a late stop) are not ours: the
    # alignment takes as many commands as there are published targets, plus the band.
    ordered = [seen[s] for s in sorted(seen)]
    pool = list(commands[:len(ordered) + ALIGNMENT_BAND])
    matched = align(len(ordered), len(pool), lambda i, j: ordered[i].index == pool[j].target_index)
    command_of: dict[int, Command] = {}
    for target, position in zip(ordered, matched, strict=True):
        if position is not None:
            command_of[target.step] = pool[position]
    used = {p for p in matched if p is not None}
    last_used = max(used, default=-1)
    report.duplicate_commands = sum(1 for p in range(last_used + 1) if p not in used)
    report.commanded = len(command_of)
    report.not_commanded = [t.step for t in ordered if t.step not in command_of]
    # Valve openings, per chamber in time order, aligned with the commanded actions in step order.
    # An opening fits a step if it is of the commanded kind, not before the step's stamp
    # (causality), and, for an inflation, not longer than commanded, and as long as commanded
    # unless the next opening followed its close within the interlock gap (the next command
    # replaced it). Kinds alternate, so a step whose valve never opened (the next command came
    # before the interlocks let it open) shows as a command without an opening.
    first_stamp = ordered[0].stamp_ms if ordered else 0.0
    opened: dict[int, set[int]] = {t.step: set() for t in ordered}
    expected_chambers: dict[int, set[int]] = {t.step: set() for t in ordered}
    for chamber in range(n_chambers):
        wanted = [(t, command_of[t.step]) for t in ordered if t.step in command_of
                  and command_of[t.step].actions[chamber]]
        mine = [e for e in edges if e.chamber == chamber and e.open_ms >= first_stamp]
        cut = [k + 1 < len(mine) and mine[k + 1].open_ms - e.close_ms <= interlock_gap_ms + PULSE_TOLERANCE_MS
               for k, e in enumerate(mine)]

        def fits(i: int, j: int) -> bool:
            (target, command), edge = wanted[i], mine[j]  # noqa: B023  (used within this iteration only)
            kind = command.actions[chamber]  # noqa: B023  (used within this iteration only)
            if edge.kind != kind or edge.open_ms < target.stamp_ms:
                return False
            if kind != INFLATE:
                return True
            open_ms, duration_ms = edge.close_ms - edge.open_ms, command.durations_ms[chamber]  # noqa: B023
            return (open_ms <= duration_ms + PULSE_TOLERANCE_MS
                    and (cut[j] or open_ms >= duration_ms - PULSE_TOLERANCE_MS))  # noqa: B023

        matched_edges = align(len(wanted), len(mine), fits)
        for (t, _), position in zip(wanted, matched_edges, strict=True):
            expected_chambers[t.step].add(chamber)
            if position is not None:
                opened[t.step].add(chamber)
                report.max_latency_ms = max(report.max_latency_ms, mine[position].open_ms - t.stamp_ms)
        report.stray_edges += len(mine) - sum(p is not None for p in matched_edges)
    for t in ordered:
        if t.step not in command_of:
            continue  # counted as not commanded
        if opened[t.step] >= expected_chambers[t.step]:
            report.pulses_seen += 1
        else:
            report.no_pulse.append(t.step)
    report.lost = sorted(set(report.not_published) | set(report.not_commanded) | set(report.no_pulse))
    return report


def synthetic_bundle(directory: Path) -> Path:
    """The fabrication tests' synthetic cylinder (one chamber, one target at 80 kPa) as a design bundle."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fabricate"))
    from fabricate_synthetic import synthetic_design, write_synthetic_bundle

    if not (directory / "design.json").is_file():
        write_synthetic_bundle(directory, synthetic_design())
    return directory


def write_stand_in_curves(path: Path, chamber_names: Sequence[str]) -> Path:
    """V(p) curves for the driver: hardware.yaml's stand-in chamber (20 to 45 cm³) for every chamber,
    named as the design's chambers, so that no FEM sweep is needed before the soak starts."""
    from pneu_ros.actuate.model import synthetic_volume_curve

    curve = synthetic_volume_curve()
    path.write_text(json.dumps({"curves": [
        {"chamber": name, "pressures": curve.pressures.tolist(), "volumes": curve.volumes.tolist()}
        for name in chamber_names]}))
    return path


def run_soak(bundle: Path, out: Path, n_steps: int, hold_s: float, domain: int, *,
             with_simulation: bool = False, say: Callable[[str], None] = lambda _line: None) -> SoakReport:
    """Play ``n_steps`` steps through the graph against the firmware in simavr on ROS ``domain``;
    logs, the sequence and the pin log go to ``out``. ``with_simulation`` also starts
    simulation_node, whose V(p) sweep the driver then waits for (else: stand-in curves from a file)."""
    from pneu_msgs.msg import PoseTarget

    from pneu_ros.actuate.hardware import load_hardware_config
    from pneu_ros.actuate.simulator import FirmwareSimulator
    from pneu_ros.graph import GraphProcesses, GraphSpec
    from pneu_ros.nodes import qos, topics
    from pneu_ros.nodes.design_node import design_message
    from pneu_ros.nodes.graph_client import GraphClient

    out.mkdir(parents=True, exist_ok=True)
    design = design_message(bundle)
    if len(design.chamber_names) != 1 or not design.target_names:
        raise ValueError(f"{bundle}: the soak's sequence is for one chamber and at least one target")
    limits = load_hardware_config().limits
    sequence = out / "soak_sequence.json"
    sequence.write_text(json.dumps(soak_sequence(design.target_names[0], n_steps, hold_s, limits.full_vent_ms)))
    nodes = ("design_node", "pose_sequencer_node", "valve_driver_node")
    overrides: dict[str, dict[str, Any]] = {
        "design_node": {"bundle_path": str(bundle)},
        "pose_sequencer_node": {"sequence_file": str(sequence), "autostart": False, "use_sim_time": True},
        "valve_driver_node": {"autostart": True}}
    if with_simulation:
        nodes = ("design_node", "simulation_node", "pose_sequencer_node", "valve_driver_node")
        overrides["simulation_node"] = {"bundle_path": str(bundle)}
    else:
        curves = write_stand_in_curves(out / "curves.json", design.chamber_names)
        overrides["valve_driver_node"]["volume_curves"] = str(curves)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    received: list[Target] = []

    def on_target(msg: Any) -> None:
        stamp_ms = msg.header.stamp.sec * 1e3 + msg.header.stamp.nanosec * 1e-6
        received.append(Target(int(msg.step), int(msg.index), stamp_ms, time.time()))

    report = SoakReport(steps=n_steps)
    with FirmwareSimulator(pin_log=out / "valve_pins.csv") as simulator:
        overrides["valve_driver_node"]["port"] = simulator.pty_path
        spec = GraphSpec.from_file(None, overrides, nodes=nodes)
        client = GraphClient("soak_client", domain_id=domain)
        try:
            client.publish_clock(lambda: simulator.sim_time_ms() / 1000.0)
            client.node.create_subscription(PoseTarget, topics.POSE_TARGET, on_target, qos.COMMANDS)
            with GraphProcesses(spec, out / "logs", env=env) as graph:
                say(f"graph started on ROS domain {domain}; firmware in simavr on {simulator.pty_path}")
                client.wait_for_driver_ready(timeout=600.0 if with_simulation else 60.0, check=graph.check)
                # Volatile topics: both of our subscriptions must have met their publisher before
                # the first step, or the first steps would be missing here, not in the graph.
                client.wait_until(lambda: client.node.count_publishers(topics.POSE_TARGET) > 0
                                  and client.node.count_publishers(topics.VALVE_COMMANDS) > 0, 30.0,
                                  "the pose target and valve command publishers", check=graph.check)
                time.sleep(qos.SERVICE_SETTLE_S)
                report.load_before = os.getloadavg()
                started = time.monotonic()
                client.call_trigger(topics.SEQUENCER_START_SERVICE)
                say(f"playing {n_steps} steps, {hold_s} s each (every {BLOCK_STEPS}th a full vent)")
                # Until the last step's command has arrived, or nothing has moved for STALL_S (lost
                # steps). No deadline on the wall clock: on a loaded machine the firmware's clock,
                # which the holds run on, runs several times slower than the wall's.
                last_count, last_change = -1, time.monotonic()
                while True:
                    graph.check()
                    count = len(received) + len(client.commands)
                    if count != last_count:
                        last_count, last_change = count, time.monotonic()
                    if any(t.step >= n_steps - 1 for t in received) and len(client.commands) >= len(received):
                        break
                    if time.monotonic() - last_change > STALL_S:
                        break
                    time.sleep(0.05)
                report.wall_s = time.monotonic() - started
                report.load_after = os.getloadavg()
                # The last pulse opens a few ms after its stamp on the firmware's clock.
                last_stamp = max((t.stamp_ms for t in received), default=0.0)
                simulator.wait_sim_time(last_stamp + 300.0)
                time.sleep(0.2)  # the harness flushes its pin log whenever it waits for the wall clock
                events = simulator.pin_events()
                with client._lock:  # noqa: SLF001  (the client's message lock)
                    commands = [Command(int(c.target_index), tuple(int(a) for a in c.actions),
                                        tuple(d * 1000.0 for d in c.durations),
                                        c.header.stamp.sec + c.header.stamp.nanosec * 1e-9) for c in client.commands]
                rx_frames = simulator.rx_frame_times()
            driver_log = (out / "logs" / "valve_driver_node.log").read_text(errors="replace")
        finally:
            client.close()
    edges = pin_edges(events, 1)
    # The raw trace, for a post-mortem of any lost step.
    (out / "trace.json").write_text(json.dumps({"targets": [dataclasses.astuple(t) for t in received],
                                                "commands": [dataclasses.astuple(c) for c in commands],
                                                "edges": [dataclasses.astuple(e) for e in edges],
                                                "rx_frames_ms": rx_frames, "n_steps": n_steps, "hold_s": hold_s}))
    analysed = analyse(n_steps, list(received), commands, edges)
    analysed.wall_s, analysed.load_before, analysed.load_after = report.wall_s, report.load_before, report.load_after
    analysed.driver_complaints = [line for line in driver_log.splitlines() if "pose target" in line]
    return analysed


def table(report: SoakReport) -> str:
    """The soak's figures as a markdown table."""
    header = ["steps", "published", "commanded", "pulses seen", "lost", "duplicates", "reordered",
              "stray openings", "max latency (ms, sim)", "wall time (s)", "steps/s",
              "load average (1 min, before/after)"]
    row = [report.steps, report.published, report.commanded, report.pulses_seen, len(report.lost), report.duplicates,
           report.reordered, report.stray_edges, f"{report.max_latency_ms:.1f}", f"{report.wall_s:.1f}",
           f"{report.steps_per_s:.2f}", f"{report.load_before[0]:.2f} / {report.load_after[0]:.2f}"]
    return "\n".join(["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
                      "| " + " | ".join(map(str, row)) + " |"])
