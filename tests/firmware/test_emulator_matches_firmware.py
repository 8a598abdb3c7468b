"""The Python emulator and the firmware, fed the same frames at the same simulated times,
answer the same and move the same pins at the same times."""

from __future__ import annotations

import pytest

from pneu_ros.actuate.client import CommandRefused
from pneu_ros.actuate.emulator import DeviceEmulator
from pneu_ros.actuate.protocol import FrameSplitter, MessageType, PulseCommand

from firmware_rig import TEST_LIMITS, settle_log, wait_sim

TOLERANCE_MS = 1.1


def test_emulator_matches_firmware_on_one_command_stream(device):
    sim, client, transport = device
    written: list[bytes] = []
    transport.on_write = written.append
    answers = []
    request = transport.request

    def recording_request(msg_type, body=b"", timeout=None):
        answer = request(msg_type, body, timeout)
        answers.append((answer.seq, answer.type, answer.body))
        return answer

    transport.request = recording_request
    start = len(sim.rx_frame_times())  # frames of the fixture's connect

    def refused(commands):
        with pytest.raises(CommandRefused):
            client.command(commands)

    client.command([PulseCommand(0, "inflate", 80), PulseCommand(1, "exhaust", 40)])
    wait_sim(sim, client, 0.12)
    client.pulse(0, "inflate", 30)
    wait_sim(sim, client, 0.01)
    client.pulse(0, "exhaust", 50)  # preempts the inflation: break-before-make, refund
    wait_sim(sim, client, 0.1)
    refused([PulseCommand(2, "inflate", TEST_LIMITS.max_pulse_ms + 1)])
    client.command([PulseCommand(3, "inflate", 100), PulseCommand(4, "inflate", 100), PulseCommand(5, "hold")])
    wait_sim(sim, client, 0.05)
    client.vent_all()
    wait_sim(sim, client, (TEST_LIMITS.full_vent_ms + 50) / 1000.0)
    client.status()
    client.pulse(3, "inflate", 350)
    wait_sim(sim, client, 0.4)
    refused([PulseCommand(3, "inflate", 300)])  # budget: 350 + 300 > 600
    client.pulse(3, "inflate", 5)
    wait_sim(sim, client, 0.03)
    client.pulse(3, "inflate", 20)  # within min_off of the last close: deferred
    wait_sim(sim, client, 0.08)
    client.status()
    firmware_events = [e for e in settle_log(sim) if e.t_ms > 0]
    rx_times = sim.rx_frame_times()

    # Replay: the fixture's frames first (HELLO, SET_LIMITS, STATUS until vented), then the recorded ones.
    # The harness feeds 500 mV to the sensor inputs: 102 counts of the 10-bit ADC at 5 V.
    emulator = DeviceEmulator(sensor=lambda chamber, now_us: round(500 / 5000 * 1023))
    replay_answers = []
    connect = list(transport.connect_writes)
    kinds = [FrameSplitter().feed(f)[0].type for f in connect]
    assert kinds[:2] == [MessageType.HELLO, MessageType.SET_LIMITS] and set(kinds[2:]) == {MessageType.STATUS}
    assert len(rx_times) == start + len(written) and start == len(connect)
    for frame, t_ms in zip(connect + written, rx_times, strict=True):
        for item in FrameSplitter().feed(emulator.feed(frame, int(round(t_ms * 1000)))):
            replay_answers.append((item.seq, item.type, item.body))
    emulator.advance(int(firmware_events[-1].t_ms * 1000) + 10_000)

    # Same answer to every request, except the STATUS uptime bytes (body[1:5]), which count
    # from each one's boot. By seq: a retransmission under load is answered twice (the same).
    def comparable(answers_list):
        out = {}
        for seq, kind, body in answers_list:
            if kind == MessageType.ACK and body[:1] == bytes([MessageType.STATUS]):
                body = body[:1] + body[5:]
            assert out.setdefault(seq, (kind, body)) == (kind, body)
        return out

    assert comparable(replay_answers[len(connect):]) == comparable(answers)

    emulated = [e for e in emulator.pin_log if e[0] <= firmware_events[-1].t_ms + 1]
    assert [(p, v) for _, p, v in emulated] == [(e.pin, e.value) for e in firmware_events]
    for (t, pin, value), e in zip(emulated, firmware_events, strict=True):
        assert abs(t - e.t_ms) <= TOLERANCE_MS, (pin, value, t, e.t_ms)
