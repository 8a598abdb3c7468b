"""The handshake's wait for a device that is still booting (the firmware-level test, with the
real firmware in simavr, is tests/firmware/test_link_loss.py)."""

from __future__ import annotations

import time

import pytest

from pneu_ros.actuate.client import ValveArrayClient
from pneu_ros.actuate.protocol import MessageType
from pneu_ros.actuate.transport import EmulatorTransport, LinkReset
from pneu_ros.errors import HardwareError


class _BootingDevice(EmulatorTransport):
    """The emulator behind a link whose first ``deaf`` HELLOs get no answer (the UART is not
    enabled yet); ``resets`` more HELLOs find the port reopened (a LinkReset) before that."""

    def __init__(self, deaf: int, resets: int = 0) -> None:
        super().__init__()
        self.deaf = deaf
        self.resets = resets
        self.hellos = 0

    def request(self, msg_type, body=b"", timeout=None):
        if msg_type == MessageType.HELLO:
            self.hellos += 1
            if self.resets:
                self.resets -= 1
                self.open()
                raise LinkReset("emulator: link was lost and reopened (device reset); retry after HELLO")
            if self.deaf:
                self.deaf -= 1
                raise HardwareError(f"emulator: no answer to HELLO seq {self.hellos - 1}")
        return super().request(msg_type, body, timeout)


def test_connect_repeats_hello_until_the_device_answers():
    transport = _BootingDevice(deaf=2, resets=1)
    client = ValveArrayClient(transport)
    transport.open()
    info = client.connect()
    assert info.n_chambers == 8 and transport.hellos == 4
    # The session belongs to the port as reopened: no second handshake before the next request.
    generation = transport.generation
    client.status()
    assert transport.generation == generation and transport.hellos == 4


def test_connect_gives_up_after_boot_wait():
    transport = _BootingDevice(deaf=10**6)
    transport.open()
    started = time.monotonic()
    with pytest.raises(HardwareError, match="no answer to HELLO"):
        ValveArrayClient(transport, boot_wait_s=0.2).connect()
    assert 0.2 <= time.monotonic() - started < 2.0
    assert not transport.is_open  # a failed handshake leaves the port closed


def test_without_boot_wait_the_first_lost_hello_fails():
    transport = _BootingDevice(deaf=1)
    transport.open()
    with pytest.raises(HardwareError, match="no answer to HELLO"):
        ValveArrayClient(transport, boot_wait_s=0.0).connect()
    assert transport.hellos == 1
