"""Fixtures running the real firmware in simavr, reached through the Python serial transport."""

from __future__ import annotations

import pytest

from pneu_ros.actuate.client import ValveArrayClient
from pneu_ros.actuate.simulator import FirmwareSimulator, build_firmware
from pneu_ros.actuate.transport import SerialTransport

from firmware_rig import TEST_LIMITS


@pytest.fixture(scope="session")
def firmware_built():
    return build_firmware()


BOOT_MS = 50.0


@pytest.fixture
def device(firmware_built):
    """(simulator, client, transport), connected, with TEST_LIMITS sent."""
    sim = FirmwareSimulator(build=False).start()
    # Talk once the board has booted, as a host does after a real board's reset: bytes that
    # reach the UART before the sketch has enabled it are lost (a cut first frame).
    sim.wait_sim_time(BOOT_MS)
    # Generous: a retransmission caused only by a slow simulator would make two streams differ.
    transport = SerialTransport(sim.pty_path, timeout=1.0, retries=3)
    client = ValveArrayClient(transport, limits=TEST_LIMITS)
    # What connect() and the wait for the boot vent wrote (HELLO, SET_LIMITS, STATUS polls, and
    # any retransmission a loaded machine caused).
    transport.connect_writes = []
    transport.on_write = transport.connect_writes.append
    try:
        client.connect()
        # The boot vent holds off inflates until it has run full_vent_ms (TEST_LIMITS: 200 ms).
        client.wait_vented(timeout_s=20.0, poll_s=0.02)
        transport.on_write = None
        yield sim, client, transport
    finally:
        client.close()
        sim.cleanup()
