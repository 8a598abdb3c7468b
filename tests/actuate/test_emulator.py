"""The device emulator through the client: interlocks, heartbeat, dedup, on a manual clock."""

from __future__ import annotations

import numpy as np
import pytest

from pneu_ros.actuate.client import CommandRefused, ValveArrayClient
from pneu_ros.actuate.emulator import DeviceEmulator
from pneu_ros.actuate.protocol import (
    ChamberState,
    FaultFlag,
    Limits,
    MessageType,
    PulseCommand,
    Reason,
    cobs_decode,
    cobs_encode,
    encode_frame,
)
from pneu_ros.actuate.simulator import PinEvent, interlock_violations, open_intervals
from pneu_ros.actuate.transport import EmulatorTransport, ManualClock

LIMITS = Limits(max_pulse_ms=500, inflate_budget_ms=1000, min_off_ms=30, heartbeat_ms=200, full_vent_ms=300,
                switch_gap_ms=5)


@pytest.fixture
def rig():
    clock = ManualClock()
    transport = EmulatorTransport(DeviceEmulator(), clock)
    client = ValveArrayClient(transport, limits=LIMITS)
    client.connect()
    # After a reset inflates are refused until the boot vent has run full_vent_ms.
    run_beating(clock, transport, client, LIMITS.full_vent_ms / 1000.0 + 0.1)
    return clock, transport, client


def events(transport):
    return [PinEvent(t, p, v) for t, p, v in transport.emulator.pin_log]


def run(clock, transport, seconds):
    clock.advance(seconds)
    transport.advance()


def run_beating(clock, transport, client, seconds, step=0.1):
    """Advance with a heartbeat every ``step`` s, as a host does."""
    for _ in range(int(round(seconds / step))):
        run(clock, transport, step)
        client.heartbeat()


def test_after_a_reset_inflates_wait_for_a_full_boot_vent():
    """A reset (brown-out, watchdog, port open) must not refill the inflate budget: the chambers
    may still hold pressure, so the boot vent counts as a full vent only after full_vent_ms."""
    clock = ManualClock()
    transport = EmulatorTransport(DeviceEmulator(), clock)
    client = ValveArrayClient(transport, limits=LIMITS)
    client.connect()
    assert all(c.budget_used_ms == 30000 for c in client.status().chambers)  # the ceiling: spent
    with pytest.raises(CommandRefused, match="BUDGET"):
        client.pulse(0, "inflate", 10)
    run_beating(clock, transport, client, LIMITS.full_vent_ms / 1000.0 - 0.1)
    with pytest.raises(CommandRefused, match="BUDGET"):
        client.pulse(0, "inflate", 10)
    run_beating(clock, transport, client, 0.2)
    assert not any(c.budget_used_ms for c in client.status().chambers)
    client.pulse(0, "inflate", 10)


def test_boot_vents_and_hello_reports_limits(rig):
    clock, transport, client = rig
    assert client.info.limits == LIMITS
    assert client.info.reset_cause_names == ("external",)
    st = client.status()
    assert all(c.state == ChamberState.VENTING and c.exhaust_open and not c.inflate_open for c in st.chambers)


def test_pulses_on_several_chambers_are_exact(rig):
    clock, transport, client = rig
    start = transport.now_us() / 1000.0
    run(clock, transport, 0.1)
    client.command([PulseCommand(0, "inflate", 120), PulseCommand(1, "inflate", 45), PulseCommand(2, "exhaust", 70)])
    run(clock, transport, 0.05)
    client.heartbeat()
    run(clock, transport, 0.15)
    ev = events(transport)
    [(a0, b0)] = open_intervals(ev, "c0_inflate")
    [(a1, b1)] = open_intervals(ev, "c1_inflate")
    # The exhaust valve was still venting: it closes first, the inflation valve opens after the gap.
    assert a0 == pytest.approx(start + 100.0 + LIMITS.switch_gap_ms) and b0 - a0 == pytest.approx(120.0)
    assert b1 - a1 == pytest.approx(45.0)
    assert open_intervals(ev, "c2_exhaust")[-1][1] == pytest.approx(start + 170.0)
    assert not interlock_violations(ev, 8)


def test_cap_and_budget_refused_and_full_vent_resets_budget(rig):
    clock, transport, client = rig
    with pytest.raises(CommandRefused, match="PULSE_CAP") as info:
        client.pulse(0, "inflate", LIMITS.max_pulse_ms + 1)
    assert info.value.reason == Reason.PULSE_CAP
    for _ in range(2):
        client.pulse(0, "inflate", 500)
        run_beating(clock, transport, client, 0.6)
    with pytest.raises(CommandRefused, match="BUDGET"):
        client.pulse(0, "inflate", 1)
    st = client.status()
    assert st.chambers[0].budget_used_ms == 1000
    assert st.fault_flags & FaultFlag.FAULT_BUDGET and st.fault_flags & FaultFlag.FAULT_CAP
    client.pulse(0, "exhaust", LIMITS.full_vent_ms - 10)
    run_beating(clock, transport, client, 0.4)
    assert client.status().chambers[0].budget_used_ms == 1000  # 290 ms is not a full vent
    client.pulse(0, "exhaust", LIMITS.full_vent_ms)
    run_beating(clock, transport, client, 0.4)
    assert client.status().chambers[0].budget_used_ms == 0
    client.pulse(0, "inflate", 100)


def test_preempted_pulse_is_refunded(rig):
    clock, transport, client = rig
    client.pulse(0, "inflate", 400)
    run(clock, transport, 0.105)
    client.pulse(0, "hold", 0)
    used = client.status().chambers[0].budget_used_ms
    assert used == 100  # 5 ms break-before-make, then 100 ms open


def test_min_off_time_defers_reopening(rig):
    clock, transport, client = rig
    client.pulse(1, "inflate", 20)
    run(clock, transport, 0.03)
    client.pulse(1, "inflate", 20)
    assert client.status().chambers[1].state == ChamberState.PENDING_INFLATE
    run(clock, transport, 0.1)
    (a1, b1), (a2, b2) = open_intervals(events(transport), "c1_inflate")
    assert a2 - b1 == pytest.approx(LIMITS.min_off_ms)
    assert b2 - a2 == pytest.approx(20.0)


def test_heartbeat_loss_vents_everything(rig):
    clock, transport, client = rig
    client.command([PulseCommand(3, "inflate", 400), PulseCommand(4, "inflate", 400)])
    t_last = transport.now_us() / 1000.0
    run(clock, transport, 0.5)
    ev = events(transport)
    assert open_intervals(ev, "c3_inflate")[-1][1] == pytest.approx(t_last + LIMITS.heartbeat_ms)
    st = client.status()
    assert st.heartbeat_trips == 1 and st.fault_flags & FaultFlag.FAULT_HEARTBEAT
    assert all(c.exhaust_open and not c.inflate_open for c in st.chambers)


def test_duplicate_is_reacked_not_reexecuted(rig):
    clock, transport, client = rig
    frame = encode_frame(200, MessageType.PULSE, bytes([5, 1, 50, 0]))
    transport.write_raw(frame)
    run(clock, transport, 0.08)
    transport.write_raw(frame)
    run(clock, transport, 0.1)
    answers = transport.unsolicited()
    assert [(a.seq, a.type) for a in answers] == [(200, MessageType.ACK)] * 2
    assert len(open_intervals(events(transport), "c5_inflate")) == 1
    assert client.status().duplicates == 1


def test_bad_frames_are_nacked_without_valve_change(rig):
    clock, transport, client = rig
    before = len(transport.emulator.pin_log)
    good = encode_frame(9, MessageType.PULSE, bytes([0, 1, 50, 0]))
    payload = bytearray(cobs_decode(good[:-1]))
    payload[4] ^= 0x01  # a flipped bit in the body, the CRC left as it was
    corrupt = cobs_encode(bytes(payload)) + b"\x00"
    transport.write_raw(bytes(corrupt) + good[:4] + b"\x00" + b"\x11\x22\x33\x00" + b"\xff" * 80 + b"\x00")
    reasons = [a.body[0] for a in transport.unsolicited()]
    assert reasons == [Reason.BAD_CRC, Reason.BAD_FRAME, Reason.BAD_FRAME, Reason.FRAME_TOO_LONG]
    assert len(transport.emulator.pin_log) == before
    with pytest.raises(CommandRefused, match="BAD_CHAMBER"):
        client.command([PulseCommand(1, "inflate", 5), PulseCommand(1, "exhaust", 5)])
    with pytest.raises(CommandRefused, match="BAD_DURATION"):
        client.pulse(2, "inflate", 0)


def test_set_limits_out_of_bounds_is_refused(rig):
    clock, transport, client = rig
    body = bytearray(b"".join(v.to_bytes(2, "little") for v in LIMITS.values()))
    body[4:6] = (1).to_bytes(2, "little")  # min_off below its floor
    transport.write_raw(encode_frame(77, MessageType.SET_LIMITS, bytes(body)))
    [answer] = transport.unsolicited()
    assert answer.type == MessageType.NACK and list(answer.body) == [Reason.BAD_LIMITS, 2]
    assert transport.emulator.limits == LIMITS


def test_random_frames_never_break_interlocks():
    rng = np.random.default_rng(3)
    emu = DeviceEmulator()
    now = (emu.limits.full_vent_ms + 100) * 1000  # past the boot vent, which holds off inflates
    emu.advance(now)
    for k in range(3000):
        now += int(rng.integers(0, 3000))
        n = int(rng.integers(1, 4))
        body = bytearray()
        for _ in range(n):
            # Drawn in the order of the PULSE item's fields: chamber, action, duration (ms, 2 bytes).
            chamber, action = int(rng.integers(0, 9)), int(rng.integers(0, 4))
            duration = int(rng.integers(0, 2500)).to_bytes(2, "little")
            body += bytes([chamber, action]) + duration
        msg = int(rng.choice([MessageType.PULSE] * 8 + [MessageType.VENT, MessageType.HEARTBEAT]))
        emu.feed(encode_frame(k, msg, bytes(body) if msg == MessageType.PULSE else b""), now)
    emu.advance(now + 3_000_000)
    ev = [PinEvent(t, p, v) for t, p, v in emu.pin_log]
    assert len(ev) > 1000
    assert not interlock_violations(ev, 8)
    limits = Limits()
    for c in range(8):
        inflate = open_intervals(ev, f"c{c}_inflate")
        closes = {p: [b for _, b in open_intervals(ev, f"c{c}_{p}")] for p in ("inflate", "exhaust")}
        for a, _ in inflate:
            # min off-time of the valve itself, break-before-make after the exhaust
            assert all(not (a - limits.min_off_ms < b < a) for b in closes["inflate"])
            assert all(not (a - limits.switch_gap_ms < b <= a) for b in closes["exhaust"])
