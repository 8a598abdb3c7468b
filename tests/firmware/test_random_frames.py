"""10,000 random frames in bursts at the real firmware: the interlocks hold on the pin log."""

from __future__ import annotations

import time

import numpy as np

from pneu_ros.actuate.protocol import (
    LIMIT_BOUNDS,
    LIMIT_FIELDS,
    FrameError,
    Limits,
    MessageType,
    Reason,
    cobs_decode,
    cobs_encode,
    encode_frame,
)
from pneu_ros.actuate.simulator import interlock_violations, open_intervals

from firmware_rig import collect

N_FRAMES = 10_000
BURST = 60
LIMITS = Limits(max_pulse_ms=50, inflate_budget_ms=300, min_off_ms=10, heartbeat_ms=1000, full_vent_ms=100,
                switch_gap_ms=2)


def random_chunks(rng: np.random.Generator, n: int) -> tuple[list[bytes], int]:
    """``n`` 0x00-terminated chunks (each answered by exactly one frame) and how many are valid frames."""
    chunks: list[bytes] = []
    valid = 0
    previous = encode_frame(0, MessageType.HEARTBEAT)
    for k in range(n):
        seq = k & 0xFF
        r = rng.random()
        if r < 0.03:
            chunk, ok = previous, True  # duplicate
        elif r < 0.70:
            items = bytearray()
            for _ in range(int(rng.integers(1, 4))):
                action = int(rng.choice(4, p=[0.1, 0.6, 0.2, 0.1]))  # hold, inflate, exhaust, invalid
                items += bytes([int(rng.integers(0, 9)), action])
                items += int(rng.integers(0, 71)).to_bytes(2, "little")
            chunk, ok = encode_frame(seq, MessageType.PULSE, bytes(items)), True
        elif r < 0.72:
            chunk, ok = encode_frame(seq, MessageType.VENT), True
        elif r < 0.82:
            chunk, ok = encode_frame(seq, MessageType.HEARTBEAT), True  # also a host that only beats
        elif r < 0.83:
            chunk, ok = encode_frame(seq, MessageType.STATUS), True
        elif r < 0.86:
            values = list(LIMITS.values())
            field = int(rng.integers(0, len(LIMIT_FIELDS)))
            values[field] = LIMIT_BOUNDS[LIMIT_FIELDS[field]]["ceiling"] + 1
            limits_body = b"".join(v.to_bytes(2, "little") for v in values)
            chunk, ok = encode_frame(seq, MessageType.SET_LIMITS, limits_body), True
        elif r < 0.88:
            chunk, ok = encode_frame(seq, int(rng.integers(7, 128))), True  # unknown type
        elif r < 0.92:
            payload = bytearray(cobs_decode(encode_frame(seq, MessageType.PULSE, bytes([1, 1, 20, 0]))[:-1]))
            payload[int(rng.integers(0, len(payload)))] ^= 1 << int(rng.integers(0, 8))
            chunk, ok = cobs_encode(bytes(payload)) + b"\x00", False  # CRC (or version) corrupted
        elif r < 0.96:
            frame = encode_frame(seq, MessageType.PULSE, bytes([2, 1, 30, 0]))
            chunk, ok = frame[:int(rng.integers(1, len(frame) - 1))] + b"\x00", False  # truncated
        else:
            chunk, ok = bytes(rng.integers(1, 256, size=int(rng.integers(1, 70)), dtype=np.uint8)) + b"\x00", False
        if ok:
            valid += 1
        previous = chunk
        chunks.append(chunk)
    return chunks, valid


def test_interlocks_hold_under_random_frames(device):
    sim, client, transport = device
    client.set_limits(LIMITS)
    before = client.status()
    chunks, _ = random_chunks(np.random.default_rng(2026), N_FRAMES)
    answers = []
    for start in range(0, N_FRAMES, BURST):
        burst = chunks[start:start + BURST]
        transport.write_raw(b"".join(burst))
        answers += collect(transport, len(burst))
    after = client.status()

    frames = [a for a in answers if not isinstance(a, FrameError)]
    assert len(frames) == N_FRAMES  # every answer itself arrived intact
    reasons = {a.body[0] for a in frames if a.type == MessageType.NACK}
    for expected in (Reason.PULSE_CAP, Reason.BUDGET, Reason.BAD_CHAMBER, Reason.BAD_ACTION, Reason.BAD_DURATION,
                     Reason.BAD_CRC, Reason.BAD_FRAME, Reason.BAD_LIMITS, Reason.UNKNOWN_TYPE, Reason.FRAME_TOO_LONG):
        assert expected in reasons, Reason(expected).name
    assert after.heartbeat_trips == before.heartbeat_trips  # the bursts kept the link alive
    assert client.hello().limits == LIMITS  # no random frame changed a limit

    time.sleep(0.3)
    ev = sim.pin_events()
    assert len(ev) > 2000
    assert not interlock_violations(ev, 8)
    for c in range(8):
        closes = {kind: [b for _, b in open_intervals(ev, f"c{c}_{kind}")] for kind in ("inflate", "exhaust")}
        for kind, other in (("inflate", "exhaust"), ("exhaust", "inflate")):
            for opened, _ in open_intervals(ev, f"c{c}_{kind}"):
                # minimum off-time of the valve itself, break-before-make after the other one
                assert not any(opened - LIMITS.min_off_ms + 0.01 < b < opened for b in closes[kind])
                assert not any(opened - LIMITS.switch_gap_ms + 0.01 < b <= opened for b in closes[other])
        # The inflate time between two full vents never exceeds the budget (each pulse may
        # run a few µs long on the loop's latency, hence the small per-pulse allowance).
        resets = [a + LIMITS.full_vent_ms for a, b in open_intervals(ev, f"c{c}_exhaust")
                  if b - a >= LIMITS.full_vent_ms]
        inflates = open_intervals(ev, f"c{c}_inflate", until_ms=ev[-1].t_ms)
        window_start = 0.0
        for reset in resets + [float("inf")]:
            inside = [(a, b) for a, b in inflates if window_start <= a < reset]
            total = sum(b - a for a, b in inside)
            assert total <= LIMITS.inflate_budget_ms + 0.3 * len(inside) + 1.1, (c, window_start, total)
            window_start = reset
