"""Recorded-bag playback: the committed sequence bag, played into valve_driver_node, must give
the golden ValveCommand stream (made by scripts/make_bag_fixtures.py from the core library)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from std_srvs.srv import Trigger

from pneu_ros.bags import deserialize, read_bag
from pneu_ros.nodes import topics

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "bags"
# The golden stream was made with every pulse run out before the next target (the bag leaves
# 3 s of slack after the longest). A target that comes sooner (the graph delivered the one
# before it late, and it on time) is credited only what ran, as it must be, and the stream
# differs. Such a playback does not test the driver's arithmetic, so the driver is vented and
# the bag played again, up to this many times in all.
PLAYBACKS = 3
# Between the driver's clock reading and the stamp of the command it publishes: a round trip
# to the emulated board (s).
STAMP_SLACK_S = 0.05


def commands_of(bag: Path) -> list:
    return [deserialize(m) for m in read_bag(bag, [topics.VALVE_COMMANDS])]


def cut_short(recorded: list) -> list[str]:
    """The commands that came before the previous command's longest pulse had run out."""
    sent_at = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in recorded]
    return [f"command {k} after {sent_at[k] - sent_at[k - 1]:.3f} s (pulses of {max(recorded[k - 1].durations):g} s)"
            for k in range(1, len(recorded))
            if sent_at[k] - sent_at[k - 1] < max(recorded[k - 1].durations, default=0.0) + STAMP_SLACK_S]


def test_sequence_bag_reproduces_the_golden_valve_commands(ros, tmp_path):
    golden = commands_of(FIXTURES / "golden_valve_commands")
    assert len(golden) == 10
    driver = ros.start("valve_driver_node", parameters={
        "port": "emulator://", "autostart": True, "volume_curves": FIXTURES / "volume_curves.json",
        "supply_pressure": 50e3})  # the fixtures' tank (scripts/make_bag_fixtures.py)
    probe = ros.node("probe")
    vent = probe.create_client(Trigger, "/valve_driver_node/vent_all")
    late: list[list[str]] = []
    for playback in range(PLAYBACKS):
        if playback:  # back to rest: every chamber empty, as the golden stream starts
            assert ros.call(vent, Trigger.Request()).success
            time.sleep(2.0)  # the 1.5 s full vent
        recorded_bag = tmp_path / f"recorded_{playback}"
        recorder = ros.start("pneu", "bag", "record", topics.VALVE_COMMANDS, "-o", str(recorded_bag),
                             "--count", str(len(golden)), "--duration", "90")
        assert ros.spin_until(lambda: {"valve_driver_node", "pneu_bag_recorder"} <= set(probe.get_node_names()))
        # The recorder subscribes once the driver's publisher is on the graph.
        assert ros.spin_until(lambda: probe.count_subscribers(topics.VALVE_COMMANDS) > 0), ros.log_of(recorder)
        player = ros.start("pneu", "bag", "play", str(FIXTURES / "sequence"), "--wait-subscribers", "10")
        assert player.wait(90) == 0, ros.log_of(player)
        assert recorder.wait(90) == 0, ros.log_of(recorder)
        recorded = commands_of(recorded_bag)
        assert len(recorded) == len(golden), ros.log_of(driver)
        late.append(cut_short(recorded))
        if not late[-1]:
            break
    assert not late[-1], f"every playback had a target that came too soon: {late}"
    for got, want in zip(recorded, golden, strict=True):
        assert got.target_index == want.target_index
        assert got.chambers.tolist() == want.chambers.tolist()
        assert got.actions.tolist() == want.actions.tolist()
        # Within 1 ms, inclusive.
        assert got.durations.tolist() == pytest.approx(want.durations.tolist(), abs=1e-3 + 1e-9)
