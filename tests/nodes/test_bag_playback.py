"""Recorded-bag playback: the committed sequence bag, played into valve_driver_node, must give
the golden ValveCommand stream (made by scripts/make_bag_fixtures.py from the core library)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pneu_ros.actuate.hardware import load_hardware_config
from pneu_ros.bags import deserialize, read_bag
from pneu_ros.nodes import topics

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "bags"


def commands_of(bag: Path) -> list:
    return [deserialize(m) for m in read_bag(bag, [topics.VALVE_COMMANDS])]


def test_sequence_bag_reproduces_the_golden_valve_commands(ros, tmp_path):
    golden = commands_of(FIXTURES / "golden_valve_commands")
    assert len(golden) == 10
    driver = ros.start("valve_driver_node", parameters={
        "port": "emulator://", "autostart": True, "volume_curves": FIXTURES / "volume_curves.json",
        "supply_pressure": 50e3})  # the fixtures' tank (scripts/make_bag_fixtures.py)
    recorded_bag = tmp_path / "recorded"
    recorder = ros.start("pneu", "bag", "record", topics.VALVE_COMMANDS, "-o", str(recorded_bag),
                         "--count", str(len(golden)), "--duration", "90")
    probe = ros.node("probe")
    assert ros.spin_until(lambda: {"valve_driver_node", "pneu_bag_recorder"} <= set(probe.get_node_names()))
    # The recorder subscribes once the driver's publisher is on the graph.
    assert ros.spin_until(lambda: probe.count_subscribers(topics.VALVE_COMMANDS) > 0), ros.log_of(recorder)
    player = ros.start("pneu", "bag", "play", str(FIXTURES / "sequence"), "--wait-subscribers", "10")
    assert player.wait(90) == 0, ros.log_of(player)
    assert recorder.wait(90) == 0, ros.log_of(recorder)
    recorded = commands_of(recorded_bag)
    assert len(recorded) == len(golden), ros.log_of(driver)
    # The golden stream holds only while every pulse has run out before the next target: the
    # bag leaves 1.5 s of slack for that. A gap below the full vent is the graph's delivery
    # jitter, not the driver's arithmetic, and is reported as such.
    sent_at = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in recorded]
    full_vent_s = load_hardware_config().limits.full_vent_ms / 1000.0
    gaps = [round(b - a, 3) for a, b in zip(sent_at, sent_at[1:], strict=False)]
    assert min(gaps) >= full_vent_s, f"targets handled {gaps} s apart, some below the {full_vent_s} s full vent"
    for got, want in zip(recorded, golden, strict=True):
        assert got.target_index == want.target_index
        assert got.chambers.tolist() == want.chambers.tolist()
        assert got.actions.tolist() == want.actions.tolist()
        # Within 1 ms, inclusive.
        assert got.durations.tolist() == pytest.approx(want.durations.tolist(), abs=1e-3 + 1e-9)
