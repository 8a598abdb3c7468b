"""Wire protocol of the valve array: codes, COBS framing, CRC-16/CCITT and message bodies.

Pure Python, no ROS and no I/O. The numbers (message types, actions, NACK reasons, fault
flags, chamber states) are read from ``firmware/protocol_codes.csv``, the same file the
firmware Makefile turns into ``protocol_codes.h``; the interlock limits' defaults, floors
and ceilings are read from ``firmware/limits.h``. The table of the protocol is
``docs/protocol.md``.

A frame on the wire is ``COBS(payload || crc16_be(payload)) 0x00`` with
``payload = version u8, seq u8, type u8, body``; multi-byte body fields are little-endian.
"""

from __future__ import annotations

import csv
import dataclasses
import enum
import re
import struct
from collections.abc import Sequence
from pathlib import Path

from ..config import shipped_dir
from ..errors import InputError

# The firmware's sources: the checkout's firmware/, or share/pneu_ros/firmware of an install.
FIRMWARE_DIR = shipped_dir("firmware", "PNEU_FIRMWARE_DIR")
CODES_CSV = FIRMWARE_DIR / "protocol_codes.csv"
LIMITS_H = FIRMWARE_DIR / "limits.h"
PINMAP_H = FIRMWARE_DIR / "pinmap.h"

HEADER_LEN = 3
CRC_LEN = 2
PULSE_ITEM_LEN = 4
#: Largest decoded payload the firmware accepts (protocol.h ``PNEU_MAX_PAYLOAD``).
MAX_PAYLOAD = 48


def _read_codes(path: Path) -> dict[str, dict[str, tuple[int, str]]]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(f"{path}: cannot read the protocol codes ({exc.strerror})") from None
    table: dict[str, dict[str, tuple[int, str]]] = {}
    for row in csv.DictReader(text.splitlines()):
        table.setdefault(row["kind"], {})[row["name"]] = (int(row["value"]), row["description"])
    return table


_CODES = _read_codes(CODES_CSV)


class MessageType(enum.IntEnum):
    """Frame types (byte 1 of every frame)."""

    HELLO = 1
    STATUS = 2
    PULSE = 3
    VENT = 4
    HEARTBEAT = 5
    SET_LIMITS = 6
    ACK = 128
    NACK = 129


class Action(enum.IntEnum):
    """What a PULSE item does to its chamber."""

    HOLD = 0
    INFLATE = 1
    EXHAUST = 2


class Reason(enum.IntEnum):
    """Why the device answered NACK (the first body byte)."""

    BAD_FRAME = 1
    BAD_CRC = 2
    BAD_VERSION = 3
    UNKNOWN_TYPE = 4
    BAD_LENGTH = 5
    BAD_CHAMBER = 6
    BAD_ACTION = 7
    PULSE_CAP = 8
    BUDGET = 9
    BAD_LIMITS = 10
    BAD_DURATION = 11
    FRAME_TOO_LONG = 12


class FaultFlag(enum.IntFlag):
    """STATUS ``fault_flags`` bits (cleared by HELLO)."""

    FAULT_HEARTBEAT = 1
    FAULT_RX_OVERFLOW = 2
    FAULT_BUDGET = 4
    FAULT_CAP = 8
    FAULT_WATCHDOG_RESET = 16


class ChamberState(enum.IntEnum):
    """A chamber's state in STATUS."""

    IDLE = 0
    INFLATING = 1
    EXHAUSTING = 2
    VENTING = 3
    PENDING_INFLATE = 4
    PENDING_EXHAUST = 5


def _check_codes(codes: dict[str, dict[str, tuple[int, str]]]) -> int:
    """The protocol version, after checking that the enums above are the firmware's codes.

    protocol_codes.csv is the one table the firmware is built from (its Makefile makes a C header
    of it); the enums are written out here so that a reader and a type checker can find them, and
    checked against the table at import so that the two cannot drift apart."""
    kinds: dict[str, type[enum.IntEnum] | type[enum.IntFlag]] = {
        "type": MessageType, "action": Action, "reason": Reason, "flag": FaultFlag, "state": ChamberState}
    for kind, members in kinds.items():
        ours = {member.name: int(member.value) for member in members}
        firmware = {name: value for name, (value, _) in codes.get(kind, {}).items()}
        if ours != firmware:
            differ = sorted(set(ours.items()) ^ set(firmware.items()))
            raise InputError(f"{CODES_CSV}: the {kind} codes differ from pneu_ros/actuate/protocol.py's "
                             f"{members.__name__}: {differ}")
    return codes["version"]["PROTOCOL_VERSION"][0]


PROTOCOL_VERSION: int = _check_codes(_CODES)
REASON_TEXT: dict[int, str] = {v: d for _, (v, d) in _CODES["reason"].items()}


class FrameError(Exception):
    """A received frame that cannot be decoded; ``reason`` is a :data:`Reason` value."""

    def __init__(self, reason: int, message: str) -> None:
        super().__init__(message)
        self.reason = reason


# ---------------------------------------------------------------- limits from limits.h

LIMIT_FIELDS: tuple[str, ...] = (
    "max_pulse_ms", "inflate_budget_ms", "min_off_ms", "heartbeat_ms", "full_vent_ms", "switch_gap_ms",
)


def _read_limits_header(path: Path) -> dict[str, dict[str, int]]:
    text = path.read_text()
    out: dict[str, dict[str, int]] = {}
    for field in LIMIT_FIELDS:
        out[field] = {}
        for which in ("DEFAULT", "FLOOR", "CEILING"):
            m = re.search(rf"#define\s+LIMIT_{field.upper()}_{which}\s+(\d+)", text)
            if m is None:
                raise InputError(f"{path}: LIMIT_{field.upper()}_{which} is not defined")
            out[field][which.lower()] = int(m.group(1))
    return out


LIMIT_BOUNDS = _read_limits_header(LIMITS_H)


@dataclasses.dataclass(frozen=True)
class Limits:
    """Interlock limits of the firmware, all in ms (``firmware/limits.h``, ``config/hardware.yaml``).

    They can only be set inside the firmware's [floor, ceiling]; there is no value that
    disables an interlock.
    """

    max_pulse_ms: int = LIMIT_BOUNDS["max_pulse_ms"]["default"]
    inflate_budget_ms: int = LIMIT_BOUNDS["inflate_budget_ms"]["default"]
    min_off_ms: int = LIMIT_BOUNDS["min_off_ms"]["default"]
    heartbeat_ms: int = LIMIT_BOUNDS["heartbeat_ms"]["default"]
    full_vent_ms: int = LIMIT_BOUNDS["full_vent_ms"]["default"]
    switch_gap_ms: int = LIMIT_BOUNDS["switch_gap_ms"]["default"]

    def __post_init__(self) -> None:
        for field in LIMIT_FIELDS:
            value = getattr(self, field)
            lo, hi = LIMIT_BOUNDS[field]["floor"], LIMIT_BOUNDS[field]["ceiling"]
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise InputError(f"limits.{field}: {value!r} is outside the firmware's [{lo}, {hi}] ms")

    def values(self) -> tuple[int, ...]:
        return tuple(getattr(self, f) for f in LIMIT_FIELDS)


def read_pin_map(path: Path = PINMAP_H) -> dict[str, int]:
    """Pin names (``c0_inflate``, ``c0_exhaust``, ...) to Arduino pin numbers, from pinmap.h."""
    text = path.read_text()

    def array(name: str) -> list[int]:
        m = re.search(rf"#define\s+{name}\s+\{{([^}}]*)\}}", text)
        if m is None:
            raise InputError(f"{path}: {name} is not defined")
        return [int(v) for v in m.group(1).split(",")]

    pins: dict[str, int] = {}
    for i, (a, b) in enumerate(zip(array("PNEU_INFLATE_PINS"), array("PNEU_EXHAUST_PINS"), strict=True)):
        pins[f"c{i}_inflate"] = a
        pins[f"c{i}_exhaust"] = b
    return pins


# ---------------------------------------------------------------- CRC and COBS

def crc16_ccitt(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection).

    >>> hex(crc16_ccitt(b"123456789"))  # the algorithm's published check value
    '0x29b1'
    """
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def cobs_encode(data: bytes) -> bytes:
    r"""Consistent Overhead Byte Stuffing: the result has no 0x00 and is at most len/254 + 1 longer.

    >>> cobs_encode(b"\x11\x00\x22")
    b'\x02\x11\x02"'
    >>> cobs_decode(cobs_encode(b"\x00\x00"))
    b'\x00\x00'
    """
    out = bytearray([0])
    code_at, code = 0, 1
    for byte in data:
        if byte == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
        else:
            out.append(byte)
            code += 1
            if code == 0xFF:
                out[code_at] = code
                code_at, code = len(out), 1
                out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises FrameError(BAD_FRAME) on invalid input."""
    out = bytearray()
    i = 0
    while i < len(data):
        code = data[i]
        i += 1
        if code == 0 or i + code - 1 > len(data) or 0 in data[i:i + code - 1]:
            raise FrameError(Reason.BAD_FRAME, "invalid COBS encoding")
        out += data[i:i + code - 1]
        i += code - 1
        if code != 0xFF and i < len(data):
            out.append(0)
    return bytes(out)


# ---------------------------------------------------------------- frames

@dataclasses.dataclass(frozen=True)
class Frame:
    """One decoded frame: header fields and the body bytes."""

    seq: int
    type: int
    body: bytes = b""
    version: int = PROTOCOL_VERSION


def encode_frame(seq: int, msg_type: int, body: bytes = b"", version: int = PROTOCOL_VERSION) -> bytes:
    r"""The bytes to put on the wire for one frame, delimiter included.

    >>> wire = encode_frame(7, MessageType.STATUS)
    >>> wire.endswith(b"\x00"), decode_frame(wire[:-1]).seq
    (True, 7)
    """
    payload = bytes([version & 0xFF, seq & 0xFF, msg_type & 0xFF]) + bytes(body)
    return cobs_encode(payload + crc16_ccitt(payload).to_bytes(2, "big")) + b"\x00"


def decode_frame(encoded: bytes) -> Frame:
    """Decode one frame (without its 0x00 delimiter); raises FrameError with the reason."""
    payload = cobs_decode(encoded)
    if len(payload) < HEADER_LEN + CRC_LEN:
        raise FrameError(Reason.BAD_FRAME, f"frame of {len(payload)} bytes, need at least {HEADER_LEN + CRC_LEN}")
    data, crc = payload[:-CRC_LEN], int.from_bytes(payload[-CRC_LEN:], "big")
    if crc16_ccitt(data) != crc:
        raise FrameError(Reason.BAD_CRC, f"CRC {crc:#06x} does not match {crc16_ccitt(data):#06x}")
    if data[0] != PROTOCOL_VERSION:
        raise FrameError(Reason.BAD_VERSION, f"protocol version {data[0]}, expected {PROTOCOL_VERSION}")
    return Frame(seq=data[1], type=data[2], body=bytes(data[HEADER_LEN:]), version=data[0])


class FrameSplitter:
    """Turns a byte stream into frames: ``feed(data)`` returns decoded Frames and FrameErrors."""

    def __init__(self, max_encoded: int = 512) -> None:
        self._buffer = bytearray()
        self._max = max_encoded

    def feed(self, data: bytes) -> list[Frame | FrameError]:
        out: list[Frame | FrameError] = []
        for byte in data:
            if byte != 0:
                if len(self._buffer) < self._max:
                    self._buffer.append(byte)
                continue
            if self._buffer:
                try:
                    out.append(decode_frame(bytes(self._buffer)))
                except FrameError as exc:
                    out.append(exc)
                self._buffer.clear()
        return out


# ---------------------------------------------------------------- message bodies

@dataclasses.dataclass(frozen=True)
class PulseCommand:
    """One chamber's part of a PULSE: ``kind`` is "inflate", "exhaust" or "hold"; ``ms`` in ms."""

    chamber: int
    kind: str
    ms: int = 0


_KIND_TO_ACTION = {"hold": 0, "inflate": 1, "exhaust": 2}


def pulse_body(commands: Sequence[PulseCommand]) -> bytes:
    """Body of a PULSE frame (chamber u8, action u8, ms u16 per item); validates field ranges only.

    The interlocks (cap, budget, one item per chamber) are the device's job: the host must not
    be the only line of defence.
    """
    body = bytearray()
    for c in commands:
        if c.kind not in _KIND_TO_ACTION:
            raise InputError(f"pulse kind {c.kind!r}: expected one of {sorted(_KIND_TO_ACTION)}")
        if not 0 <= c.chamber <= 255:
            raise InputError(f"pulse chamber {c.chamber}: expected 0..255")
        if not 0 <= c.ms <= 0xFFFF:
            raise InputError(f"pulse ms {c.ms}: expected 0..65535")
        body += struct.pack("<BBH", c.chamber, Action[c.kind.upper()], c.ms)
    return bytes(body)


def limits_body(limits: Limits) -> bytes:
    return struct.pack("<6H", *limits.values())


@dataclasses.dataclass(frozen=True)
class DeviceInfo:
    """HELLO answer: versions, chamber count, reset cause (MCUSR bits), sensor mask, limits."""

    protocol_version: int
    firmware_version: tuple[int, int, int]
    n_chambers: int
    reset_cause: int
    sensor_mask: int
    limits: Limits

    @property
    def reset_cause_names(self) -> tuple[str, ...]:
        names = ("power-on", "external", "brown-out", "watchdog")
        return tuple(n for bit, n in enumerate(names) if self.reset_cause & (1 << bit))


def parse_hello(data: bytes) -> DeviceInfo:
    if len(data) != 7 + 12:
        raise FrameError(Reason.BAD_LENGTH, f"HELLO answer of {len(data)} bytes, expected 19")
    proto, major, minor, patch, n, cause, mask = data[:7]
    return DeviceInfo(proto, (major, minor, patch), n, cause, mask, Limits(*struct.unpack("<6H", data[7:])))


def parse_limits(data: bytes) -> Limits:
    if len(data) != 12:
        raise FrameError(Reason.BAD_LENGTH, f"SET_LIMITS answer of {len(data)} bytes, expected 12")
    return Limits(*struct.unpack("<6H", data))


@dataclasses.dataclass(frozen=True)
class ChamberStatus:
    """One chamber in a STATUS answer. ``remaining_ms`` is None while venting (no end)."""

    state: int
    inflate_open: bool
    exhaust_open: bool
    remaining_ms: int | None
    budget_used_ms: int
    pressure_raw: int | None


@dataclasses.dataclass(frozen=True)
class DeviceStatus:
    """STATUS answer: uptime (ms), fault flags, reset cause, versions, counters, per-chamber state."""

    uptime_ms: int
    fault_flags: int
    reset_cause: int
    protocol_version: int
    firmware_version: tuple[int, int, int]
    frames_ok: int
    crc_errors: int
    frame_errors: int
    nacks: int
    duplicates: int
    heartbeat_trips: int
    chambers: tuple[ChamberStatus, ...]


_STATUS_HEAD = struct.Struct("<IBBBBBBB6H")
_STATUS_CHAMBER = struct.Struct("<BBHHH")


def parse_status(data: bytes) -> DeviceStatus:
    if len(data) < _STATUS_HEAD.size:
        raise FrameError(Reason.BAD_LENGTH, f"STATUS answer of {len(data)} bytes is too short")
    (uptime, flags, cause, proto, major, minor, patch, n,
     frames_ok, crc_errors, frame_errors, nacks, duplicates, heartbeat_trips) = _STATUS_HEAD.unpack_from(data)
    if len(data) != _STATUS_HEAD.size + n * _STATUS_CHAMBER.size:
        raise FrameError(Reason.BAD_LENGTH, f"STATUS answer of {len(data)} bytes for {n} chambers")
    chambers = []
    for i in range(n):
        chamber_offset = _STATUS_HEAD.size + i * _STATUS_CHAMBER.size
        state, valves, remaining, used, raw = _STATUS_CHAMBER.unpack_from(data, chamber_offset)
        chambers.append(ChamberStatus(state, bool(valves & 1), bool(valves & 2),
                                      None if remaining == 0xFFFF else remaining, used,
                                      None if raw == 0xFFFF else raw))
    return DeviceStatus(uptime, flags, cause, proto, (major, minor, patch), frames_ok, crc_errors, frame_errors,
                        nacks, duplicates, heartbeat_trips, chambers=tuple(chambers))
