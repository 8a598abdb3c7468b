"""SerialTransport over a real pty against the emulator: retries, retransmit, reconnect, timeouts."""

from __future__ import annotations

import os
import threading
import time

import pytest

from pneu_ros.actuate.client import ValveArrayClient
from pneu_ros.actuate.emulator import DeviceEmulator
from pneu_ros.actuate.protocol import Limits, MessageType
from pneu_ros.actuate.transport import SerialTransport
from pneu_ros.errors import HardwareError, InputError


class PtyDevice:
    """The emulator behind a pty, on the wall clock; can drop or corrupt the next frames."""

    def __init__(self) -> None:
        self.master, slave = os.openpty()
        self.path = os.ttyname(slave)
        self._slave = slave
        self.emulator = DeviceEmulator()
        self.drop_frames = 0
        self.corrupt_replies = 0
        self._t0 = time.monotonic()
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _now(self) -> int:
        return int((time.monotonic() - self._t0) * 1e6)

    def _run(self) -> None:
        import select

        pending = b""
        while not self._stop:
            ready, _, _ = select.select([self.master], [], [], 0.01)
            if not ready:
                self.emulator.advance(self._now())
                continue
            pending += os.read(self.master, 4096)
            while b"\x00" in pending:
                frame, pending = pending.split(b"\x00", 1)
                if self.drop_frames:
                    self.drop_frames -= 1
                    continue
                reply = self.emulator.feed(frame + b"\x00", self._now())
                if self.corrupt_replies and reply:
                    self.corrupt_replies -= 1
                    reply = reply[:2] + bytes([reply[2] ^ 0x40]) + reply[3:]
                os.write(self.master, reply)

    def close(self) -> None:
        self._stop = True
        self._thread.join()
        os.close(self.master)
        os.close(self._slave)


@pytest.fixture
def pty_device():
    dev = PtyDevice()
    yield dev
    dev.close()


def test_request_retries_and_duplicate_is_not_reexecuted(pty_device):
    transport = SerialTransport(pty_device.path, timeout=0.1, retries=3)
    client = ValveArrayClient(transport, limits=Limits(full_vent_ms=100))
    client.connect()
    client.wait_vented(timeout_s=5.0)  # the boot vent, before any inflate is accepted
    pty_device.drop_frames = 1  # the first PULSE never arrives: retransmitted with the same seq
    client.pulse(2, "inflate", 30)
    pty_device.corrupt_replies = 1  # the device's answer is damaged: the host retransmits
    client.pulse(3, "inflate", 30)
    time.sleep(0.1)
    st = client.status()
    assert st.duplicates == 1  # the retransmission after a lost answer was re-ACKed only
    log = pty_device.emulator.pin_log
    assert [p for _, p, v in log if v == 1].count("c3_inflate") == 1
    assert [p for _, p, v in log if v == 1].count("c2_inflate") == 1
    client.close()


def test_no_answer_is_a_hardware_error(pty_device):
    transport = SerialTransport(pty_device.path, timeout=0.05, retries=2)
    transport.open()
    pty_device.drop_frames = 10
    with pytest.raises(HardwareError, match="no answer to STATUS seq 0 after 3 attempts"):
        transport.request(MessageType.STATUS)
    transport.close()


def test_reconnect_after_link_loss_says_hello_again(pty_device):
    transport = SerialTransport(pty_device.path, timeout=0.1, retries=1, backoff_s=0.01)
    client = ValveArrayClient(transport)
    client.connect()
    generation = transport.generation
    transport._serial.close()  # the USB cable is pulled under the reader thread
    time.sleep(0.1)
    st = client.status()  # reopens with backoff, HELLO, then the request
    assert transport.generation == generation + 1 and st.frames_ok >= 3
    client.close()


def test_bad_port_and_parameters(tmp_path):
    with pytest.raises(HardwareError, match="cannot open"):
        SerialTransport(str(tmp_path / "no-such-port")).open()
    with pytest.raises(InputError, match="timeout, backoff must be > 0"):
        SerialTransport("loop://", timeout=0)
    loop = SerialTransport("loop://", timeout=0.02, retries=1)  # echoes our own frames: never an answer
    loop.open()
    with pytest.raises(HardwareError, match="no answer to HELLO"):
        ValveArrayClient(loop).hello()
    loop.close()


class _SlowClock:
    """A device clock running at ``rate`` times the wall clock (a simulated board on a busy machine)."""

    def __init__(self, rate: float) -> None:
        self.rate = rate
        self.start = time.monotonic()

    def __call__(self) -> float:
        return self.rate * (time.monotonic() - self.start)


def test_wait_vented_counts_the_devices_clock_not_the_walls():
    from pneu_ros.actuate.transport import EmulatorTransport

    # The boot vent runs full_vent_ms (1.5 s) on the device's clock: 7.5 s of wall time at a fifth
    # of real time, more than a 4 s timeout on the wall would allow.
    client = ValveArrayClient(EmulatorTransport(DeviceEmulator(), _SlowClock(0.2)))
    client.connect()
    started = time.monotonic()
    status = client.wait_vented(timeout_s=4.0, poll_s=0.05)
    assert not any(c.budget_used_ms for c in status.chambers)
    assert time.monotonic() - started > 4.0


def test_wait_vented_gives_up_on_a_device_whose_clock_stands_still(monkeypatch):
    from pneu_ros.actuate import client as client_module
    from pneu_ros.actuate.transport import EmulatorTransport

    monkeypatch.setattr(client_module, "WALL_PATIENCE", 3.0)
    client = ValveArrayClient(EmulatorTransport(DeviceEmulator(), _SlowClock(0.0)))
    client.connect()
    started = time.monotonic()
    with pytest.raises(HardwareError, match=r"after 0\.0 s on the device's clock"):
        client.wait_vented(timeout_s=0.3, poll_s=0.05)
    assert 0.8 < time.monotonic() - started < 3.0
