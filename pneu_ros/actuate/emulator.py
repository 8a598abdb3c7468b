"""A pure-Python emulator of the valve-array firmware: same protocol, same interlocks.

It follows ``firmware/valve_array.ino`` step for step (state machine per chamber on a µs
clock, one frame per loop pass) so that fast unit tests and the ROS node-graph tests can run
without simavr; ``tests/firmware`` checks it against the firmware on one command stream.
Time is given by the caller (``now_us``), which makes it deterministic; the emulator never
reads a clock itself. Pin changes are logged as ``(t_ms, pin_name, value)`` like the
harness's pin log.
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Callable

from .protocol import (
    CRC_LEN,
    HEADER_LEN,
    MAX_PAYLOAD,
    PROTOCOL_VERSION,
    PULSE_ITEM_LEN,
    Action,
    ChamberState,
    FaultFlag,
    LIMIT_BOUNDS,
    LIMIT_FIELDS,
    FrameError,
    Limits,
    MessageType,
    Reason,
    cobs_decode,
    cobs_encode,
    crc16_ccitt,
)

#: The firmware version this emulator follows (protocol.h PNEU_FW_MAJOR/MINOR/PATCH).
FIRMWARE_VERSION = (1, 0, 2)
_WDRF = 0x08
_PORF = 0x01


@dataclasses.dataclass
class _Valve:
    name: str
    open: bool = False
    min_off_elapsed: bool = True
    gap_elapsed: bool = True
    changed_us: int = 0


@dataclasses.dataclass
class _Chamber:
    inflate: _Valve
    exhaust: _Valve
    has_sensor: bool
    want: int = 0  # 0 none, 1 inflate, 2 exhaust
    latched: bool = False
    running: bool = False
    vent_credited: bool = False
    duration_us: int = 0
    started_us: int = 0
    budget_used_ms: int = 0


class DeviceEmulator:
    """The device: feed it received bytes with the time, get the bytes it answers.

    ``sensor`` (optional) maps ``(chamber, now_us)`` to a raw ADC count for chambers with a
    sensor, so a plant model can close the loop; without it, sensor chambers read 0.
    """

    def __init__(self, n_chambers: int = 8, sensor_mask: int = 0b11, reset_cause: int = _PORF,
                 sensor: Callable[[int, int], int] | None = None, now_us: int = 0) -> None:
        self.n_chambers = n_chambers
        self.sensor_mask = sensor_mask
        self.reset_cause = reset_cause
        self.sensor = sensor
        self.pin_log: list[tuple[float, str, int]] = []
        self.reset(now_us, reset_cause)

    # -------------------------------------------------------------- lifecycle

    def reset(self, now_us: int, reset_cause: int = _PORF) -> None:
        """Power-on / port-open reset: defaults, counters cleared, every chamber vented."""
        self.reset_cause = reset_cause
        self.limits = Limits()
        self.fault_flags = 0
        self.counters = {k: 0 for k in ("frames_ok", "crc_errors", "frame_errors", "nacks",
                                        "duplicates", "heartbeat_trips")}
        self.boot_us = now_us
        self._now = now_us
        self.last_valid_us = now_us
        self.heartbeat_armed = False
        self._rx = bytearray()
        self._rx_overflow = False
        self._last: tuple[int, int] | None = None
        self._reply = b""
        for ch in getattr(self, "chambers", []):
            for v in (ch.inflate, ch.exhaust):
                if v.open:
                    self._log(now_us, v.name, 0)
        self.chambers = [
            _Chamber(_Valve(f"c{i}_inflate", changed_us=now_us), _Valve(f"c{i}_exhaust", changed_us=now_us),
                     bool(self.sensor_mask & (1 << i)))
            for i in range(self.n_chambers)
        ]
        for ch in self.chambers:
            # As the firmware: spent until the boot vent has run full_vent_ms (no reset refills it).
            ch.budget_used_ms = LIMIT_BOUNDS["inflate_budget_ms"]["ceiling"]
        self._vent_all(now_us)

    # -------------------------------------------------------------- valves

    def _log(self, now_us: int, name: str, value: int) -> None:
        self.pin_log.append((now_us / 1000.0, name, value))

    def _write(self, v: _Valve, is_open: bool, now_us: int) -> None:
        if v.open == is_open:
            return
        v.open = is_open
        v.changed_us = now_us
        v.min_off_elapsed = v.gap_elapsed = False
        self._log(now_us, v.name, int(is_open))

    def _age(self, v: _Valve, now_us: int) -> None:
        if v.open:
            return
        off = now_us - v.changed_us
        if off >= self.limits.min_off_ms * 1000:
            v.min_off_elapsed = True
        if off >= self.limits.switch_gap_ms * 1000:
            v.gap_elapsed = True

    @staticmethod
    def _remaining_inflate_ms(c: _Chamber, now_us: int) -> int:
        if c.want != 1:
            return 0
        if not c.running:
            return c.duration_us // 1000
        elapsed = now_us - c.started_us
        return 0 if elapsed >= c.duration_us else (c.duration_us - elapsed) // 1000

    def _release(self, c: _Chamber, now_us: int) -> None:
        refund = self._remaining_inflate_ms(c, now_us)
        c.budget_used_ms = max(0, c.budget_used_ms - refund)
        c.want, c.running, c.latched = 0, False, False

    def _step_chamber(self, c: _Chamber, now_us: int) -> None:
        self._age(c.inflate, now_us)
        self._age(c.exhaust, now_us)
        if c.want == 0:
            self._write(c.inflate, False, now_us)
            self._write(c.exhaust, False, now_us)
            return
        mine, other = (c.inflate, c.exhaust) if c.want == 1 else (c.exhaust, c.inflate)
        self._write(other, False, now_us)
        if not c.running:
            if mine.open or (mine.min_off_elapsed and other.gap_elapsed):
                if not mine.open:
                    c.vent_credited = False
                self._write(mine, True, now_us)
                c.running, c.started_us = True, now_us
            return
        if c.want == 2 and not c.vent_credited and now_us - mine.changed_us >= self.limits.full_vent_ms * 1000:
            c.vent_credited = True
            c.budget_used_ms = 0
        if not c.latched and now_us - c.started_us >= c.duration_us:
            self._write(mine, False, now_us)
            c.want, c.running = 0, False

    def _vent_all(self, now_us: int) -> None:
        for c in self.chambers:
            self._release(c, now_us)
            c.want, c.latched = 2, True
            self._step_chamber(c, now_us)

    def step(self, now_us: int) -> None:
        """One pass of loop() without input: chamber timers and the heartbeat watchdog."""
        for c in self.chambers:
            self._step_chamber(c, now_us)
        if self.heartbeat_armed and now_us - self.last_valid_us >= self.limits.heartbeat_ms * 1000:
            self.heartbeat_armed = False
            self.counters["heartbeat_trips"] += 1
            self.fault_flags |= FaultFlag.FAULT_HEARTBEAT
            self._vent_all(now_us)

    def _next_event_us(self) -> int | None:
        """The earliest future time at which step() would change something, or None."""
        times: list[int] = []
        lim = self.limits
        for c in self.chambers:
            for v in (c.inflate, c.exhaust):
                if not v.open and not v.min_off_elapsed:
                    times.append(v.changed_us + lim.min_off_ms * 1000)
                if not v.open and not v.gap_elapsed:
                    times.append(v.changed_us + lim.switch_gap_ms * 1000)
            if c.running and not c.latched:
                times.append(c.started_us + c.duration_us)
            if c.want == 2 and c.running and not c.vent_credited:
                times.append(c.exhaust.changed_us + lim.full_vent_ms * 1000)
        if self.heartbeat_armed:
            times.append(self.last_valid_us + lim.heartbeat_ms * 1000)
        future = [t for t in times if t > self._now]
        return min(future) if future else None

    def advance(self, until_us: int) -> None:
        """Run the device up to ``until_us``, stepping exactly at every timer edge on the way.

        The firmware's loop() polls micros() every few µs; stepping at the edges reproduces
        it without simulating every pass.
        """
        while True:
            t = self._next_event_us()
            if t is None or t > until_us:
                break
            self._now = t
            self.step(t)
        self._now = max(self._now, until_us)
        self.step(self._now)

    # -------------------------------------------------------------- frames

    def feed(self, data: bytes, now_us: int) -> bytes:
        """Bytes received at ``now_us``; returns the bytes the device sends back."""
        self.advance(now_us)
        out = bytearray()
        for byte in data:
            if byte != 0:
                if len(self._rx) < MAX_PAYLOAD + 8:
                    self._rx.append(byte)
                else:
                    self._rx_overflow = True
                continue
            self.step(now_us)
            if self._rx_overflow:
                self.counters["frame_errors"] += 1
                self.fault_flags |= FaultFlag.FAULT_RX_OVERFLOW
                out += self._nack_unframed(0, Reason.FRAME_TOO_LONG)
            elif self._rx:
                out += self._handle(bytes(self._rx), now_us)
            self._rx.clear()
            self._rx_overflow = False
            self.step(now_us)
        return bytes(out)

    @staticmethod
    def _encode(payload: bytes) -> bytes:
        return cobs_encode(payload + crc16_ccitt(payload).to_bytes(2, "big")) + b"\x00"

    def _nack_unframed(self, seq: int, reason: int) -> bytes:
        self.counters["nacks"] += 1
        return self._encode(bytes([PROTOCOL_VERSION, seq, MessageType.NACK, reason, 0]))

    def _nack(self, seq: int, reason: int, detail: int) -> bytes:
        self.counters["nacks"] += 1
        return bytes([PROTOCOL_VERSION, seq, MessageType.NACK, reason, detail & 0xFF])

    def _ack(self, seq: int, acked: int, data: bytes = b"") -> bytes:
        return bytes([PROTOCOL_VERSION, seq, MessageType.ACK, acked]) + data

    def _handle(self, encoded: bytes, now_us: int) -> bytes:
        try:
            payload = cobs_decode(encoded)
        except FrameError:
            payload = None
        if payload is None or len(payload) < HEADER_LEN + CRC_LEN:
            self.counters["frame_errors"] += 1
            seq = payload[1] if payload is not None and len(payload) >= 2 else 0
            return self._nack_unframed(seq, Reason.BAD_FRAME)
        data, crc = payload[:-CRC_LEN], int.from_bytes(payload[-CRC_LEN:], "big")
        if crc16_ccitt(data) != crc:
            self.counters["crc_errors"] += 1
            return self._nack_unframed(data[1], Reason.BAD_CRC)
        seq, msg_type, body = data[1], data[2], data[HEADER_LEN:]
        if data[0] != PROTOCOL_VERSION:
            return self._nack_unframed(seq, Reason.BAD_VERSION)
        self.counters["frames_ok"] += 1
        self.last_valid_us = now_us
        self.heartbeat_armed = True
        if msg_type != MessageType.HELLO and self._last == (seq, crc):
            self.counters["duplicates"] += 1
            return self._encode(self._reply)
        if msg_type == MessageType.HELLO:
            reply = self._nack(seq, Reason.BAD_LENGTH, 0) if body else self._hello(seq)
        elif msg_type == MessageType.STATUS:
            reply = self._nack(seq, Reason.BAD_LENGTH, 0) if body else self._status(seq, now_us)
        elif msg_type == MessageType.PULSE:
            reply = self._pulse(seq, body, now_us)
        elif msg_type == MessageType.VENT:
            if body:
                reply = self._nack(seq, Reason.BAD_LENGTH, 0)
            else:
                self._vent_all(now_us)
                reply = self._ack(seq, MessageType.VENT)
        elif msg_type == MessageType.HEARTBEAT:
            reply = self._nack(seq, Reason.BAD_LENGTH, 0) if body else self._ack(seq, MessageType.HEARTBEAT)
        elif msg_type == MessageType.SET_LIMITS:
            reply = self._set_limits(seq, body)
        else:
            reply = self._nack(seq, Reason.UNKNOWN_TYPE, msg_type)
        self._last = (seq, crc)
        self._reply = reply
        return self._encode(reply)

    def _limits_bytes(self) -> bytes:
        return struct.pack("<6H", *self.limits.values())

    def _hello(self, seq: int) -> bytes:
        self.fault_flags = FaultFlag.FAULT_WATCHDOG_RESET if self.reset_cause & _WDRF else 0
        head = bytes([PROTOCOL_VERSION, *FIRMWARE_VERSION, self.n_chambers, self.reset_cause, self.sensor_mask])
        return self._ack(seq, MessageType.HELLO, head + self._limits_bytes())

    def _status(self, seq: int, now_us: int) -> bytes:
        c = self.counters
        out = bytearray(struct.pack("<IBBBBBBB6H", ((now_us - self.boot_us) // 1000) & 0xFFFFFFFF,
                                    int(self.fault_flags), self.reset_cause, PROTOCOL_VERSION,
                                    *FIRMWARE_VERSION, self.n_chambers,
                                    *(c[k] & 0xFFFF for k in ("frames_ok", "crc_errors", "frame_errors",
                                                               "nacks", "duplicates", "heartbeat_trips"))))
        for i, ch in enumerate(self.chambers):
            raw = 0xFFFF
            if ch.has_sensor:
                raw = int(self.sensor(i, now_us)) if self.sensor is not None else 0
            out += struct.pack("<BBHHH", self.chamber_state(i), int(ch.inflate.open) | (int(ch.exhaust.open) << 1),
                               self._remaining_ms(ch, now_us), min(ch.budget_used_ms, 0xFFFF), raw & 0xFFFF)
        return self._ack(seq, MessageType.STATUS, bytes(out))

    def chamber_state(self, i: int) -> int:
        c = self.chambers[i]
        if c.want == 1:
            return ChamberState.INFLATING if c.running else ChamberState.PENDING_INFLATE
        if c.want == 2:
            if c.latched:
                return ChamberState.VENTING
            return ChamberState.EXHAUSTING if c.running else ChamberState.PENDING_EXHAUST
        return ChamberState.IDLE

    @staticmethod
    def _remaining_ms(c: _Chamber, now_us: int) -> int:
        if c.want == 0:
            return 0
        if c.latched:
            return 0xFFFF
        if not c.running:
            return c.duration_us // 1000
        elapsed = now_us - c.started_us
        return 0 if elapsed >= c.duration_us else (c.duration_us - elapsed) // 1000

    def _pulse(self, seq: int, body: bytes, now_us: int) -> bytes:
        n = len(body) // PULSE_ITEM_LEN
        if not body or len(body) % PULSE_ITEM_LEN or n > self.n_chambers:
            return self._nack(seq, Reason.BAD_LENGTH, 0)
        items = [struct.unpack_from("<BBH", body, k * PULSE_ITEM_LEN) for k in range(n)]
        seen: set[int] = set()
        for k, (ch, action, ms) in enumerate(items):
            if ch >= self.n_chambers or ch in seen:
                return self._nack(seq, Reason.BAD_CHAMBER, k)
            seen.add(ch)
            if action > Action.EXHAUST:
                return self._nack(seq, Reason.BAD_ACTION, k)
            if action == Action.HOLD:
                continue
            if ms == 0:
                return self._nack(seq, Reason.BAD_DURATION, k)
            if ms > self.limits.max_pulse_ms:
                self.fault_flags |= FaultFlag.FAULT_CAP
                return self._nack(seq, Reason.PULSE_CAP, k)
            if action == Action.INFLATE:
                c = self.chambers[ch]
                used = c.budget_used_ms - min(c.budget_used_ms, self._remaining_inflate_ms(c, now_us))
                if used + ms > self.limits.inflate_budget_ms:
                    self.fault_flags |= FaultFlag.FAULT_BUDGET
                    return self._nack(seq, Reason.BUDGET, k)
        for ch, action, ms in items:
            c = self.chambers[ch]
            self._release(c, now_us)
            if action == Action.INFLATE:
                c.want = 1
                c.budget_used_ms += ms
            elif action == Action.EXHAUST:
                c.want = 2
            c.duration_us = ms * 1000
            self._step_chamber(c, now_us)
        return self._ack(seq, MessageType.PULSE)

    def _set_limits(self, seq: int, body: bytes) -> bytes:
        if len(body) != 12:
            return self._nack(seq, Reason.BAD_LENGTH, 0)
        values = struct.unpack("<6H", body)
        try:
            limits = Limits(*values)
        except ValueError:
            for k, (field, v) in enumerate(zip(LIMIT_FIELDS, values, strict=True)):
                if not LIMIT_BOUNDS[field]["floor"] <= v <= LIMIT_BOUNDS[field]["ceiling"]:
                    return self._nack(seq, Reason.BAD_LIMITS, k)
            raise
        self.limits = limits
        return self._ack(seq, MessageType.SET_LIMITS, self._limits_bytes())
