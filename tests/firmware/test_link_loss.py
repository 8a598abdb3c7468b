"""Link loss with the shipped limits: every exhaust valve open within 300 ms of the host's last
frame (issue 21), measured on the simulated clock of the real firmware; and the first HELLO sent
straight after a boot is answered (the client repeats it until the device listens)."""

from __future__ import annotations

import subprocess
import time

import pytest

from pneu_ros.actuate.client import ValveArrayClient
from pneu_ros.actuate.emulator import DeviceEmulator
from pneu_ros.actuate.hardware import load_hardware_config
from pneu_ros.actuate.protocol import FrameSplitter, Limits, MessageType, PulseCommand
from pneu_ros.actuate.simulator import FIRMWARE_ELF, HARNESS, FirmwareSimulator, open_intervals, read_pin_log
from pneu_ros.actuate.transport import SerialTransport
from pneu_ros.errors import HardwareError

from firmware_rig import settle_log

#: Issue 21: from the host's last frame to every exhaust valve open.
VENT_DEADLINE_MS = 300.0
TOLERANCE_MS = 1.1
BAUD = 115200
N_CHAMBERS = 8


def _wire_ms(frame: bytes) -> float:
    """Time (ms) a frame takes on the wire: 10 bits per byte."""
    return len(frame) * 10.0 / BAUD * 1000.0


def _open_from(events, pin: str) -> float:
    """Start (ms) of the interval in which ``pin`` is open at the end of the log."""
    intervals = open_intervals(events, pin)
    assert intervals and intervals[-1][1] == float("inf"), f"{pin} is not open at the end: {intervals}"
    return intervals[-1][0]


@pytest.mark.parametrize("source", ["firmware boot defaults", "config/hardware.yaml"])
def test_link_loss_opens_every_exhaust_within_300_ms(firmware_built, source):
    """The worst case of the vent: chamber 2's exhaust pulse ends 1 ms before the watchdog trips,
    so its valve must wait out min_off_ms before it reopens; chambers 0 and 1 are inflating (their
    exhausts wait the break-before-make gap); 3 holds; 4..7 are still venting from boot."""
    limits = None if source == "firmware boot defaults" else load_hardware_config().limits
    sim = FirmwareSimulator(build=False).start()
    try:
        sim.wait_sim_time(50.0)  # the sketch has enabled its UART (see test_first_hello_...)
        transport = SerialTransport(sim.pty_path, timeout=1.0, retries=3)
        written: list[bytes] = []
        transport.on_write = written.append
        client = ValveArrayClient(transport, limits=limits)
        info = client.connect()
        if limits is None:
            assert info.limits == Limits()  # what the firmware boots with: firmware/limits.h
        in_force = info.limits
        client.wait_vented(timeout_s=20.0, poll_s=0.02)  # inflates wait for the boot vent
        last = in_force.heartbeat_ms - 1
        client.command([PulseCommand(0, "inflate", in_force.max_pulse_ms),
                        PulseCommand(1, "inflate", in_force.max_pulse_ms),
                        PulseCommand(2, "exhaust", last), PulseCommand(3, "hold")])
        # The host goes silent: wait on the simulated clock, sending nothing.
        sim.wait_sim_time(sim.sim_time_ms() + in_force.heartbeat_ms + in_force.min_off_ms + 100)
        events = settle_log(sim)
        rx_times = sim.rx_frame_times()
        client.close()
    finally:
        sim.cleanup()

    assert len(rx_times) == len(written)  # every frame the host wrote reached the UART, in order
    # The host's last frame, from its first byte on the wire (its delimiter is logged).
    last_frame = rx_times[-1] - _wire_ms(written[-1]) + _wire_ms(b"\x00")
    trip = rx_times[-1] + in_force.heartbeat_ms
    opened = {c: _open_from(events, f"c{c}_exhaust") for c in range(N_CHAMBERS)}
    latency = max(opened.values()) - last_frame
    assert latency <= VENT_DEADLINE_MS, (
        f"{source}: every exhaust open {latency:.1f} ms after the host's last frame, over {VENT_DEADLINE_MS:.0f} ms "
        f"(heartbeat_ms {in_force.heartbeat_ms}, min_off_ms {in_force.min_off_ms}; per chamber "
        f"{ {c: round(t - last_frame, 1) for c, t in opened.items()} })")
    # The worst case was exercised: chamber 2's exhaust closed just before the trip and waited
    # its off-time; the inflating chambers' exhausts waited the gap.
    c2_closed = open_intervals(events, "c2_exhaust")[-2][1]
    assert trip - 2.0 - TOLERANCE_MS <= c2_closed <= trip
    assert opened[2] >= c2_closed + in_force.min_off_ms
    for c in (0, 1):
        [*_, (_, inflate_closed)] = open_intervals(events, f"c{c}_inflate")
        assert trip <= inflate_closed <= trip + TOLERANCE_MS
        earliest_exhaust = inflate_closed + in_force.switch_gap_ms
        assert earliest_exhaust <= opened[c] <= earliest_exhaust + TOLERANCE_MS
    print(f"{source}: last host frame -> all {N_CHAMBERS} exhausts open in {latency:.1f} ms")

    # The Python emulator, fed the same frames at the same simulated times, vents the same.
    emulator = DeviceEmulator(sensor=lambda chamber, now_us: round(500 / 5000 * 1023))
    for frame, t_ms in zip(written, rx_times, strict=True):
        FrameSplitter().feed(emulator.feed(frame, int(round(t_ms * 1000))))
    emulator.advance(int((trip + in_force.min_off_ms + 50) * 1000))
    # From the frame before the PULSE on: the emulator switches at the delimiter's time, the
    # firmware a few tens of µs later (decoding), so a cut at the PULSE itself could split them.
    emulated = [e for e in emulator.pin_log if e[0] > rx_times[-2]]
    firmware = [(e.t_ms, e.pin, e.value) for e in events if e.t_ms > rx_times[-2]]
    assert [(p, v) for _, p, v in emulated] == [(p, v) for _, p, v in firmware]
    for (t, pin, value), (t_fw, _, _) in zip(emulated, firmware, strict=True):
        assert abs(t - t_fw) <= TOLERANCE_MS, (pin, value, t, t_fw)


class _BootOnFirstByte:
    """The simavr harness holding the board in reset until the host's first byte (a real Uno that
    the port's DTR line resets): that first frame lands while setup() still runs."""

    def __init__(self, folder) -> None:
        folder.mkdir()
        self.pin_log = folder / "pins.csv"
        self.rx_log = folder / "rx.txt"
        self.stderr_path = folder / "stderr.txt"
        with self.stderr_path.open("w") as stderr:
            self.proc = subprocess.Popen(
                [str(HARNESS), str(FIRMWARE_ELF), "--link", str(folder / "uart"), "--pin-log", str(self.pin_log),
                 "--rx-log", str(self.rx_log), "--boot-on-first-byte"],
                stdout=subprocess.PIPE, stderr=stderr, text=True)
        assert self.proc.stdout is not None
        self.pty_path = self.proc.stdout.readline().strip()
        assert self.pty_path, self.stderr_path.read_text()

    def rx_frame_times(self) -> list[float]:
        return [float(x) for x in self.rx_log.read_text().split()] if self.rx_log.exists() else []

    def uart_enabled_after_ms(self) -> float:
        """setup() vents every chamber, then enables the UART: the last boot vent pin change."""
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            boot = [e.t_ms for e in read_pin_log(self.pin_log) if e.pin.endswith("_exhaust") and e.value and e.t_ms > 0]
            if len(boot) >= N_CHAMBERS:
                return max(boot[:N_CHAMBERS])
            time.sleep(0.01)
        raise AssertionError(f"no boot vent in {self.pin_log}")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.communicate(timeout=5)


def test_first_hello_straight_after_boot_is_answered(firmware_built, tmp_path):
    """The first HELLO reaches the UART before setup() has enabled it and is lost (the firmware
    cannot answer bytes its UART never received); connect() repeats HELLO until it is answered,
    without counting on the transport's retransmissions (retries=0 here)."""
    for attempt, boot_wait_s in enumerate((0.0, 3.0)):
        harness = _BootOnFirstByte(tmp_path / f"run{attempt}")
        hellos: list[bytes] = []
        transport = SerialTransport(harness.pty_path, timeout=0.25, retries=0)
        transport.on_write = hellos.append
        client = ValveArrayClient(transport, boot_wait_s=boot_wait_s)
        try:
            if boot_wait_s == 0.0:
                # Without the wait, the first HELLO goes unanswered: what this test guards against.
                with pytest.raises(HardwareError, match="no answer to HELLO"):
                    client.connect()
                continue
            t0 = time.monotonic()
            info = client.connect()
            took = time.monotonic() - t0
            hellos = list(hellos)
            assert info.n_chambers == N_CHAMBERS and client.status().frames_ok >= 1
        finally:
            client.close()
            rx = harness.rx_frame_times()
            uart_on = harness.uart_enabled_after_ms()
            harness.stop()
        # The first HELLO really came straight after boot: its last byte entered the UART
        # before setup() had finished (and enabled the UART).
        assert rx[0] < uart_on, (rx, uart_on)
        assert len(hellos) >= 2 and all(FrameSplitter().feed(f)[0].type == MessageType.HELLO for f in hellos)
        # A lost HELLO costs one transport timeout, not the whole boot wait.
        assert took < 2.0, took
