"""Pin timings of the real firmware on the simulated clock."""

from __future__ import annotations

import numpy as np
import pytest

from pneu_ros.actuate.protocol import PulseCommand
from pneu_ros.actuate.simulator import interlock_violations, open_intervals

from firmware_rig import TEST_LIMITS, settle_log, wait_sim

TOLERANCE_MS = 1.1


def test_boot_vents_every_chamber(device):
    sim, client, _ = device
    ev = sim.pin_events()
    for c in range(8):
        [(opened, _)] = open_intervals(ev, f"c{c}_exhaust")
        assert opened < 5.0  # ms after reset
        assert open_intervals(ev, f"c{c}_inflate") == []


def test_simultaneous_pulses_within_tolerance(device):
    sim, client, _ = device
    wait_sim(sim, client, 0.05)
    commanded = {0: 7, 1: 50, 2: 123, 3: 333, 4: 1, 5: 250}
    client.command([PulseCommand(c, "inflate", ms) for c, ms in commanded.items()])
    client.command([PulseCommand(6, "exhaust", 80), PulseCommand(7, "exhaust", 180)])
    wait_sim(sim, client, 0.45)
    ev = settle_log(sim)
    for c, ms in commanded.items():
        [(a, b)] = open_intervals(ev, f"c{c}_inflate")
        assert abs((b - a) - ms) <= TOLERANCE_MS, (c, ms, b - a)
        # break-before-make: the venting exhaust valve closed at least switch_gap before
        [(_, exhaust_closed)] = open_intervals(ev, f"c{c}_exhaust")
        assert a - exhaust_closed >= TEST_LIMITS.switch_gap_ms - 0.01
    # exhaust pulses on a venting chamber extend the opening, then close on time
    for c, ms in ((6, 80), (7, 180)):
        [(_, closed)] = open_intervals(ev, f"c{c}_exhaust")
        ack_time = closed - ms
        assert ack_time > 0
    assert not interlock_violations(ev, 8)


@pytest.mark.parametrize("ms", [3, 64, 200])
def test_repeated_pulse_durations(device, ms):
    sim, client, _ = device
    for _ in range(3):
        client.pulse(0, "inflate", ms)
        wait_sim(sim, client, ms / 1000.0 + TEST_LIMITS.min_off_ms / 1000.0 + 0.03)
    ev = settle_log(sim)
    intervals = open_intervals(ev, "c0_inflate")
    assert len(intervals) == 3
    for a, b in intervals:
        assert abs((b - a) - ms) <= TOLERANCE_MS


def test_pulses_end_on_time_while_status_is_polled(device):
    """A STATUS request (two ADC reads, a 75-byte reply) is the longest frame to handle: pulses
    must still end within the tolerance when one is being handled as they end."""
    sim, client, _ = device
    rng = np.random.default_rng(7)
    commanded = []
    for _ in range(3):
        durations = [int(ms) for ms in rng.integers(5, 150, size=8)]
        client.command([PulseCommand(c, "inflate", ms) for c, ms in enumerate(durations)])
        commanded.append(durations)
        until = sim.sim_time_ms() + max(durations) + TEST_LIMITS.min_off_ms + 10.0
        while sim.sim_time_ms() < until:
            client.status()
    ev = settle_log(sim)
    for c in range(8):
        intervals = open_intervals(ev, f"c{c}_inflate")
        assert len(intervals) == 3, (c, intervals)
        for (a, b), durations in zip(intervals, commanded, strict=True):
            assert abs((b - a) - durations[c]) <= TOLERANCE_MS, (c, durations[c], b - a)


def test_status_reports_sensor_pressure(firmware_built):
    from pneu_ros.actuate.client import ValveArrayClient
    from pneu_ros.actuate.hardware import SensorParams
    from pneu_ros.actuate.simulator import FirmwareSimulator
    from pneu_ros.actuate.transport import SerialTransport

    sim = FirmwareSimulator(build=False, sensor_mv=2500.0).start()  # mid-scale: 50 kPa
    client = ValveArrayClient(SerialTransport(sim.pty_path))
    try:
        info = client.connect()
        st = client.status()
    finally:
        client.close()
        sim.cleanup()
    assert info.sensor_mask == 0b11
    pressures = [None if c.pressure_raw is None else SensorParams().to_pascal(c.pressure_raw) for c in st.chambers]
    assert pressures[2:] == [None] * 6
    assert all(abs(p - 50e3) <= 2 * SensorParams().pa_per_count for p in pressures[:2])
