"""Codec: CRC, COBS, frames, bodies, codes and limits read from the firmware's files."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from pneu_ros.actuate.protocol import (
    LIMIT_BOUNDS,
    PROTOCOL_VERSION,
    Frame,
    FrameError,
    FrameSplitter,
    Limits,
    MessageType,
    PulseCommand,
    Reason,
    cobs_decode,
    cobs_encode,
    crc16_ccitt,
    decode_frame,
    encode_frame,
    parse_hello,
    parse_status,
    pulse_body,
)
from pneu_ros.errors import InputError


def test_crc16_ccitt_false_check_value():
    # The catalogue check value of CRC-16/CCITT-FALSE.
    assert crc16_ccitt(b"123456789") == 0x29B1
    assert crc16_ccitt(b"") == 0xFFFF


@pytest.mark.parametrize("seed", range(5))
def test_cobs_round_trip_random(seed):
    rng = np.random.default_rng(seed)
    for length in (0, 1, 253, 254, 255, 600):
        data = bytes(rng.integers(0, 4, size=length, dtype=np.uint8))  # many zeros
        enc = cobs_encode(data)
        assert 0 not in enc
        assert len(enc) <= length + length // 254 + 1
        assert cobs_decode(enc) == data


def test_cobs_long_run_without_zeros():
    data = bytes(range(1, 256)) * 3
    assert cobs_decode(cobs_encode(data)) == data


@pytest.mark.parametrize("bad", [b"\x05\x01\x02", b"\x02\x00\x01", b"\x00"])
def test_cobs_decode_rejects_invalid(bad):
    with pytest.raises(FrameError, match="invalid COBS") as info:
        cobs_decode(bad)
    assert info.value.reason == Reason.BAD_FRAME


def test_frame_round_trip_and_layout():
    wire = encode_frame(7, MessageType.PULSE, b"\x00\x01\x32\x00")
    assert wire.endswith(b"\x00") and 0 not in wire[:-1]
    payload = cobs_decode(wire[:-1])
    assert payload[:3] == bytes([PROTOCOL_VERSION, 7, MessageType.PULSE])
    assert int.from_bytes(payload[-2:], "big") == crc16_ccitt(payload[:-2])
    assert decode_frame(wire[:-1]) == Frame(7, MessageType.PULSE, b"\x00\x01\x32\x00")


def test_decode_errors_carry_reasons():
    wire = bytearray(encode_frame(1, MessageType.STATUS)[:-1])
    wire[2] ^= 0x10
    with pytest.raises(FrameError, match="CRC") as info:
        decode_frame(bytes(wire))
    assert info.value.reason == Reason.BAD_CRC
    with pytest.raises(FrameError, match="at least") as info:
        decode_frame(cobs_encode(b"\x01\x02"))
    assert info.value.reason == Reason.BAD_FRAME
    with pytest.raises(FrameError, match="protocol version") as info:
        decode_frame(encode_frame(1, MessageType.STATUS, version=PROTOCOL_VERSION + 1)[:-1])
    assert info.value.reason == Reason.BAD_VERSION


def test_splitter_handles_partial_and_garbage():
    a, b = encode_frame(1, MessageType.HELLO), encode_frame(2, MessageType.STATUS)
    s = FrameSplitter()
    stream = b"\x00\x00" + a + b"\x13\x37\x00" + b
    out = s.feed(stream[:5]) + s.feed(stream[5:])
    assert [type(x).__name__ for x in out] == ["Frame", "FrameError", "Frame"]
    assert out[0].seq == 1 and out[2].seq == 2


def test_pulse_body_layout_and_errors():
    body = pulse_body([PulseCommand(3, "inflate", 500), PulseCommand(1, "hold")])
    assert body == struct.pack("<BBHBBH", 3, 1, 500, 1, 0, 0)
    with pytest.raises(InputError, match="pulse kind 'blow'"):
        pulse_body([PulseCommand(0, "blow", 1)])
    with pytest.raises(InputError, match="pulse ms 70000"):
        pulse_body([PulseCommand(0, "inflate", 70000)])
    with pytest.raises(InputError, match="pulse chamber -1"):
        pulse_body([PulseCommand(-1, "inflate", 1)])


def test_limits_bounds_come_from_limits_h():
    assert Limits().max_pulse_ms == LIMIT_BOUNDS["max_pulse_ms"]["default"]
    for field, b in LIMIT_BOUNDS.items():
        assert b["floor"] >= 1 and b["floor"] <= b["default"] <= b["ceiling"], field
    with pytest.raises(InputError, match=r"limits.min_off_ms: 0 is outside"):
        Limits(min_off_ms=0)
    with pytest.raises(InputError, match=r"limits.heartbeat_ms: 60000 is outside"):
        Limits(heartbeat_ms=60000)


def test_parse_hello_and_status_lengths():
    info = parse_hello(bytes([1, 1, 0, 0, 8, 0x08, 3]) + struct.pack("<6H", *Limits().values()))
    assert info.reset_cause_names == ("watchdog",) and info.n_chambers == 8
    with pytest.raises(FrameError, match="HELLO answer of 3 bytes"):
        parse_hello(b"\x01\x02\x03")
    head = struct.pack("<IBBBBBBB6H", 10, 0, 1, 1, 1, 0, 0, 1, 1, 2, 3, 4, 5, 6)
    st = parse_status(head + struct.pack("<BBHHH", 3, 2, 0xFFFF, 0, 0xFFFF))
    assert st.chambers[0].remaining_ms is None and st.chambers[0].pressure_raw is None
    assert (st.frames_ok, st.heartbeat_trips, st.firmware_version) == (1, 6, (1, 0, 0))
    with pytest.raises(FrameError, match="for 1 chambers"):
        parse_status(head)


def test_protocol_doc_lists_every_code_and_limit():
    from pathlib import Path

    from pneu_ros.actuate.protocol import CODES_CSV, _read_codes

    doc = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text()
    for kind, table in _read_codes(CODES_CSV).items():
        if kind in ("action", "reason", "flag", "state"):
            for name, (value, _) in table.items():
                assert f"| `{name}` | {value} |" in doc, (kind, name)
    for field, b in LIMIT_BOUNDS.items():
        assert f"| `{field}` | {b['default']} | {b['floor']} | {b['ceiling']} |" in doc, field


def test_the_enums_are_checked_against_the_firmwares_code_table():
    """protocol.py writes the codes out; the firmware is built from protocol_codes.csv. A code that
    differs between the two fails the import, naming the kind and the code."""
    import copy

    from pneu_ros.actuate import protocol

    assert protocol._check_codes(protocol._CODES) == protocol.PROTOCOL_VERSION
    changed = copy.deepcopy(protocol._CODES)
    changed["reason"]["BUDGET"] = (99, "moved")
    with pytest.raises(InputError, match=r"the reason codes differ .*Reason: \[\('BUDGET', 9\), \('BUDGET', 99\)\]"):
        protocol._check_codes(changed)
    del changed["reason"]["BUDGET"]
    changed["state"]["PAUSED"] = (6, "a state the host does not know")
    with pytest.raises(InputError, match="the reason codes differ"):
        protocol._check_codes(changed)
    changed["reason"]["BUDGET"] = (9, "back")
    with pytest.raises(InputError, match=r"the state codes differ .*PAUSED"):
        protocol._check_codes(changed)
