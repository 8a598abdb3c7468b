"""A fast subset of the graph soak (benchmarks/bench_graph_soak.py, issue 21.7): 50 sequence steps
through design_node, pose_sequencer_node and valve_driver_node against the firmware in simavr,
each traced from the published target to its valve command and its pin in the simulator.

Each step is held 0.3 s. A host that falls behind by about a step's hold (the sequencer or the
driver, under CPU load) sends two steps' commands at once, and the firmware obeys the second
before break-before-make lets the first open its valve: the 10,000-step benchmark saw that 6
times at a load average of 10 with 0.1 s steps (benchmarks/README.md). At 0.3 s the host would
have to lag by 0.3 s on the firmware's clock, three times the worst seen in that soak."""

from __future__ import annotations

import pytest

from pneu_ros.actuate.simulator import build_firmware

import graph_soak

STEPS = 50
HOLD_S = 0.3  # s (the benchmark's default is 0.1: module docstring)


@pytest.fixture(scope="module")
def soak_bundle(tmp_path_factory):
    build_firmware()
    return graph_soak.synthetic_bundle(tmp_path_factory.mktemp("soak") / "bundle")


@pytest.mark.timeout(120)
def test_every_sequence_step_reaches_the_firmware(ros, soak_bundle, tmp_path):
    report = graph_soak.run_soak(soak_bundle, tmp_path / "soak", STEPS, HOLD_S, ros.domain_id)
    detail = (graph_soak.table(report), report.lost[:10], report.driver_complaints[:5])
    assert report.published == STEPS, detail
    assert report.commanded == STEPS, detail
    assert report.pulses_seen == STEPS, detail
    assert not report.lost and report.duplicates == 0 and report.reordered == 0, detail
    assert report.stray_edges == 0, detail
    # Each step's valve opened within a few ms of its stamp, long before the next step.
    assert report.max_latency_ms < HOLD_S * 1000.0 / 2, detail


def test_the_trace_finds_a_lost_step_and_a_duplicated_command():
    """The analysis counts what the soak is there to catch (so that the test above can fail)."""
    targets = [graph_soak.Target(step, 0 if step % 2 == 0 else -1, 100.0 * step) for step in range(6)]
    inflate, vent = graph_soak.Command(0, (1,), (50.0,)), graph_soak.Command(-1, (2,), (1500.0,))
    # Step 3 (a rest) has no command; step 0's command came twice.
    commands = [inflate, inflate, vent, inflate, inflate, vent]
    edges = [graph_soak.Edge(0, 1, 100.0 * s + 3, 100.0 * s + 53) if s % 2 == 0 else
             graph_soak.Edge(0, 2, 100.0 * s + 3, 100.0 * s + 100) for s in range(6) if s != 3]
    report = graph_soak.analyse(6, targets, commands, edges)
    assert report.published == 6
    assert report.not_commanded == [3] and report.duplicate_commands == 1
    # A step without a command is counted there only, not again as a command without an opening.
    assert report.no_pulse == [] and report.lost == [3]
    assert report.pulses_seen == 5 and report.max_latency_ms == pytest.approx(3.0)
    # A pulse that ran longer than commanded is no opening of its step, and a stray one.
    long = graph_soak.analyse(1, targets[:1], [inflate], [graph_soak.Edge(0, 1, 3.0, 80.0)])
    assert long.no_pulse == [0] and long.stray_edges == 1
