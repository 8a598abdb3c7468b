"""Interlocks of the real firmware: heartbeat vent, cap, budget, min off-time, bad frames."""

from __future__ import annotations


import pytest

from pneu_ros.actuate.client import CommandRefused
from pneu_ros.actuate.protocol import (
    FaultFlag,
    Limits,
    MessageType,
    PulseCommand,
    Reason,
    cobs_decode,
    cobs_encode,
    encode_frame,
)
from pneu_ros.actuate.simulator import open_intervals

from firmware_rig import TEST_LIMITS, collect, settle_log, wait_sim

TOLERANCE_MS = 1.1


def test_heartbeat_loss_vents_within_configured_time(device):
    sim, client, _ = device
    client.command([PulseCommand(0, "inflate", 390), PulseCommand(1, "inflate", 390), PulseCommand(2, "hold")])
    # The host goes silent: wait on the simulated clock, without sending anything.
    sim.wait_sim_time(sim.sim_time_ms() + TEST_LIMITS.heartbeat_ms + 100)
    ev = settle_log(sim)
    # The last valid frame: when its 0x00 delimiter entered the UART (simulated clock).
    last_frame = sim.rx_frame_times()[-1]
    deadline = last_frame + TEST_LIMITS.heartbeat_ms
    for c in (0, 1):
        [(_, closed)] = open_intervals(ev, f"c{c}_inflate")  # long before its 390 ms end
        assert deadline <= closed <= deadline + TOLERANCE_MS, (c, closed - last_frame)
    for c in range(8):
        exhaust = open_intervals(ev, f"c{c}_exhaust")
        assert exhaust[-1][1] == float("inf")  # open, and stays open
        # at once, or after the break-before-make gap where an inflation valve just closed
        assert exhaust[-1][0] <= deadline + TEST_LIMITS.switch_gap_ms + TOLERANCE_MS
        assert all(b <= deadline + TOLERANCE_MS for _, b in open_intervals(ev, f"c{c}_inflate"))
    [(reopened, _)] = [iv for iv in open_intervals(ev, "c2_exhaust") if iv[0] > last_frame]
    assert deadline <= reopened <= deadline + TOLERANCE_MS  # c2 was holding: no gap needed
    st = client.status()
    assert st.heartbeat_trips == 1 and st.fault_flags & FaultFlag.FAULT_HEARTBEAT


def test_pulse_cap_and_budget(device):
    sim, client, _ = device
    before = len(sim.pin_events())
    with pytest.raises(CommandRefused, match="PULSE_CAP"):
        client.pulse(0, "inflate", TEST_LIMITS.max_pulse_ms + 1)
    with pytest.raises(CommandRefused, match="PULSE_CAP"):
        client.pulse(0, "exhaust", TEST_LIMITS.max_pulse_ms + 1)
    assert len(settle_log(sim)) == before
    client.pulse(0, "inflate", 350)
    wait_sim(sim, client, 0.4)
    with pytest.raises(CommandRefused, match="BUDGET") as info:
        client.pulse(0, "inflate", 251)
    assert info.value.reason == Reason.BUDGET
    client.pulse(0, "inflate", 250)  # exactly the rest of the 600 ms budget
    wait_sim(sim, client, 0.3)
    with pytest.raises(CommandRefused, match="BUDGET"):
        client.pulse(0, "inflate", 1)
    st = client.status()
    assert st.chambers[0].budget_used_ms == TEST_LIMITS.inflate_budget_ms
    assert st.fault_flags & FaultFlag.FAULT_BUDGET and st.fault_flags & FaultFlag.FAULT_CAP
    ev = settle_log(sim)
    opened = sum(b - a for a, b in open_intervals(ev, "c0_inflate"))
    assert opened <= TEST_LIMITS.inflate_budget_ms + 2 * TOLERANCE_MS
    client.pulse(0, "exhaust", TEST_LIMITS.full_vent_ms)  # a full vent re-zeroes the budget
    wait_sim(sim, client, TEST_LIMITS.full_vent_ms / 1000.0 + 0.05)
    assert client.status().chambers[0].budget_used_ms == 0
    client.pulse(0, "inflate", 100)


def test_min_off_time_and_limits_bounds(device):
    sim, client, transport = device
    client.pulse(3, "inflate", 20)
    wait_sim(sim, client, 0.03)
    client.pulse(3, "inflate", 20)  # 10 ms after closing: deferred to min_off
    wait_sim(sim, client, 0.1)
    (a1, b1), (a2, b2) = open_intervals(settle_log(sim), "c3_inflate")
    assert a2 - b1 >= TEST_LIMITS.min_off_ms - 0.01
    assert a2 - b1 <= TEST_LIMITS.min_off_ms + TOLERANCE_MS
    assert abs((b2 - a2) - 20) <= TOLERANCE_MS
    for bad in ({"min_off_ms": 4}, {"heartbeat_ms": 10_000}):
        values = dict(TEST_LIMITS.__dict__, **bad)
        body = b"".join(int(v).to_bytes(2, "little") for v in values.values())
        answer = transport.request(MessageType.SET_LIMITS, body)
        assert answer.type == MessageType.NACK and answer.body[0] == Reason.BAD_LIMITS
    assert client.hello().limits == TEST_LIMITS


def _corrupt_crc(frame: bytes) -> bytes:
    payload = bytearray(cobs_decode(frame[:-1]))
    payload[-3] ^= 0x04
    return cobs_encode(bytes(payload)) + b"\x00"


def test_bad_and_duplicate_frames(device):
    sim, client, transport = device
    wait_sim(sim, client, 0.02)
    before = sim.pin_events()
    pulse = encode_frame(150, MessageType.PULSE, bytes([4, 1, 40, 0]))
    garbage = bytes(range(1, 40)) + b"\x00" + b"\x07" * 100 + b"\x00"
    transport.write_raw(garbage + _corrupt_crc(pulse) + pulse[:5] + b"\x00" +
                        encode_frame(151, MessageType.STATUS, version=9))
    answers = collect(transport, 5)
    reasons = [a.body[0] for a in answers]
    assert reasons == [Reason.BAD_FRAME, Reason.FRAME_TOO_LONG, Reason.BAD_CRC, Reason.BAD_FRAME, Reason.BAD_VERSION]
    assert settle_log(sim) == before  # no valve moved
    transport.write_raw(pulse)
    first = collect(transport, 1)
    transport.write_raw(pulse)  # a retransmission: same seq, same bytes
    second = collect(transport, 1)
    assert first == second and first[0].type == MessageType.ACK and first[0].seq == 150
    wait_sim(sim, client, 0.1)
    [(a, b)] = open_intervals(settle_log(sim), "c4_inflate")
    assert abs((b - a) - 40) <= TOLERANCE_MS
    st = client.status()
    assert st.duplicates == 1 and st.crc_errors == 1 and st.frame_errors >= 3


def test_limits_yaml_within_firmware_bounds():
    from pneu_ros.actuate.hardware import load_hardware_config

    assert isinstance(load_hardware_config().limits, Limits)


def test_after_boot_inflates_wait_until_the_boot_vent_has_run(firmware_built):
    """A reset must not refill the inflate budget (the chambers may still hold pressure): the
    boot vent counts as a full vent only once it has run full_vent_ms."""
    from pneu_ros.actuate.client import ValveArrayClient
    from pneu_ros.actuate.simulator import FirmwareSimulator
    from pneu_ros.actuate.transport import SerialTransport

    sim = FirmwareSimulator(build=False).start()
    try:
        sim.wait_sim_time(50.0)  # the sketch has enabled its UART
        client = ValveArrayClient(SerialTransport(sim.pty_path, timeout=1.0, retries=3), limits=TEST_LIMITS)
        client.connect()
        assert all(c.budget_used_ms == 30000 for c in client.status().chambers)  # the ceiling: spent
        booted_ms = sim.sim_time_ms()
        with pytest.raises(CommandRefused, match="BUDGET"):
            client.pulse(0, "inflate", 10)
        client.wait_vented(timeout_s=20.0, poll_s=0.02)
        # Credited once the exhaust pins (opened at boot) have been open full_vent_ms.
        assert sim.sim_time_ms() >= TEST_LIMITS.full_vent_ms
        assert sim.sim_time_ms() - booted_ms < TEST_LIMITS.full_vent_ms + 150
        client.pulse(0, "inflate", 10)
        client.close()
    finally:
        sim.cleanup()
