"""Link soak: a healthy link under CPU load must never trip the heartbeat watchdog.

    .venv/bin/python benchmarks/bench_link_soak.py [--seconds 600] [--load 2]
                                                 [--heartbeat-s S] [--heartbeat-ms MS]

Two devices are soaked at once, each behind its own ``ValveArrayClient`` in this process:

- the real firmware in simavr. Its clock is simulated, and on a 2-core machine simavr runs at
  most about 0.6x real time (less under load), so host beats look closer together to it than
  to a real board: zero trips here is necessary, not sufficient;
- the Python emulator of the firmware (``DeviceEmulator``, checked pin for pin against it by
  tests/firmware/test_emulator_matches_firmware.py) on the wall clock. It keeps real time and
  sees every frame the moment the host's thread writes it, so every scheduling delay of the
  host reaches its watchdog in full: the faithful figure for a real board.

The host heartbeats with ``ValveArrayClient.start_heartbeat`` every ``serial.heartbeat_interval_s``
(config/hardware.yaml, 0.08 s) against ``limits.heartbeat_ms`` (250 ms) and meanwhile does what
a valve driver does: STATUS every 0.2 s and, every second, a 10 ms inflate on one chamber then a
20 ms exhaust. ``--load`` busy-loop processes compete for the CPU the whole time.

A false vent is the watchdog venting while the host kept beating. It is counted by the device
(STATUS ``heartbeat_trips``) and on the pins (all 8 exhaust valves open at once: the workload
never opens more than one). Also printed: the longest gap between two valid frames on each
device's clock. Prints one markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import os
import threading
import time

import numpy as np

from pneu_ros.actuate.client import ValveArrayClient
from pneu_ros.actuate.emulator import DeviceEmulator
from pneu_ros.actuate.hardware import load_hardware_config
from pneu_ros.actuate.protocol import PulseCommand
from pneu_ros.actuate.simulator import FirmwareSimulator, build_firmware
from pneu_ros.actuate.transport import EmulatorTransport, SerialTransport
from pneu_ros.errors import HardwareError

N_CHAMBERS = 8
STATUS_PERIOD_S = 0.2
PULSE_PERIOD_S = 1.0


def busy_loop() -> None:
    """One process' worth of CPU load, until terminated."""
    while True:
        pass


class RecordingEmulator(DeviceEmulator):
    """The emulator, noting the time (µs) of every frame delimiter it receives."""

    def __init__(self) -> None:
        self.frame_times_us: list[int] = []
        super().__init__()

    def feed(self, data: bytes, now_us: int) -> bytes:
        self.frame_times_us += [now_us] * data.count(0)
        return super().feed(data, now_us)


def all_exhausts_open_count(events: list[tuple[float, str, int]]) -> int:
    """How many times all N_CHAMBERS exhaust valves became open together; events (t_ms, pin, 0/1)."""
    state: dict[str, int] = {}
    count, was_all = 0, False
    for _, pin, value in events:
        state[pin] = value
        now_all = all(state.get(f"c{c}_exhaust") for c in range(N_CHAMBERS))
        if now_all and not was_all:
            count += 1
        was_all = now_all
    return count


@dataclasses.dataclass
class Link:
    """One device and the host's work on it."""

    name: str
    client: ValveArrayClient
    errors: list[str] = dataclasses.field(default_factory=list)
    pulses: int = 0
    trips_before: int = 0
    trips: int = 0

    def prepare(self, heartbeat_s: float) -> None:
        """Connect, wait for the boot vent, close every valve, start beating (the other link's
        preparation and the load's start take seconds: the link must stay alive meanwhile)."""
        self.client.connect()
        self.client.wait_vented(timeout_s=20.0)
        # Every valve closed: a watchdog vent now shows on the pins.
        self.client.command([PulseCommand(c, "hold") for c in range(N_CHAMBERS)])
        self.client.start_heartbeat(heartbeat_s)

    def work(self, until: float) -> None:
        """A valve driver's requests, beside the heartbeat thread, until the wall time ``until``."""
        self.trips_before = self.client.status().heartbeat_trips
        next_status = next_pulse = time.monotonic()
        while (now := time.monotonic()) < until:
            try:
                if now >= next_pulse:
                    chamber = (self.pulses // 2) % N_CHAMBERS
                    inflate = self.pulses % 2 == 0
                    self.client.pulse(chamber, "inflate" if inflate else "exhaust", 10 if inflate else 20)
                    self.pulses += 1
                    next_pulse += PULSE_PERIOD_S / 2
                if now >= next_status:
                    self.client.status()
                    next_status += STATUS_PERIOD_S
            except HardwareError as exc:
                self.errors.append(str(exc))
            time.sleep(max(0.0, min(next_status, next_pulse, until) - time.monotonic()))
        self.trips = self.client.status().heartbeat_trips - self.trips_before
        self.client.stop_heartbeat()


def soak(seconds: float, load: int, heartbeat_s: float, heartbeat_ms: int) -> list[tuple[str, str, str]]:
    hardware = load_hardware_config()
    limits = dataclasses.replace(hardware.limits, heartbeat_ms=heartbeat_ms)
    build_firmware()
    sim = FirmwareSimulator(build=False).start()
    emulator = RecordingEmulator()
    load_procs: list[multiprocessing.Process] = []
    try:
        sim.wait_sim_time(50.0)  # the sketch has enabled its UART
        firmware_transport = SerialTransport(sim.pty_path, timeout=hardware.serial.timeout_s,
                                             retries=hardware.serial.retries)
        firmware = Link("firmware in simavr", ValveArrayClient(firmware_transport, limits=limits))
        emulated = Link("emulator, wall clock", ValveArrayClient(EmulatorTransport(emulator), limits=limits))
        links = (firmware, emulated)
        for link in links:
            link.prepare(heartbeat_s)
        ctx = multiprocessing.get_context("spawn")
        load_procs = [ctx.Process(target=busy_loop, daemon=True) for _ in range(load)]
        for proc in load_procs:
            proc.start()
        load_start = os.getloadavg()
        rx_start, emulated_start = len(sim.rx_frame_times()), len(emulator.frame_times_us)
        sim_start, pins_start = sim.sim_time_ms(), len(emulator.pin_log)
        wall_start = time.monotonic()
        threads = [threading.Thread(target=link.work, args=(wall_start + seconds,)) for link in links]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        wall_s = time.monotonic() - wall_start
        sim_s = (sim.sim_time_ms() - sim_start) / 1000.0
        load_end = os.getloadavg()
        time.sleep(0.05)
        firmware_pins = [(e.t_ms, e.pin, e.value) for e in sim.pin_events() if e.t_ms >= sim_start]
        firmware_rx = np.array(sim.rx_frame_times()[rx_start:])
        for link in links:
            link.client.close()
    finally:
        for proc in load_procs:
            proc.terminate()
            proc.join(timeout=5)
        sim.cleanup()

    emulator_rx = np.array(emulator.frame_times_us[emulated_start:]) / 1000.0
    rows = [("duration", f"{wall_s:.0f} s wall", f"{sim_s:.0f} s simulated ({sim_s / wall_s:.2f}x real time)")]
    rows.append(("CPU load", f"{load} busy-loop processes, load average {load_start[0]:.2f} at the start and "
                             f"{load_end[0]:.2f} at the end ({os.cpu_count()} cores)", ""))
    rows.append(("heartbeat period / watchdog timeout", f"{heartbeat_s * 1000:.0f} ms / {heartbeat_ms} ms", ""))
    columns = []
    for link, rx, pins in ((emulated, emulator_rx, emulator.pin_log[pins_start:]),
                           (firmware, firmware_rx, firmware_pins)):
        gaps = np.diff(rx)
        columns.append((
            f"{len(rx)} ({link.pulses} PULSE)",
            f"{gaps.max():.1f} ms (99.9 %: {np.percentile(gaps, 99.9):.1f} ms, median {np.median(gaps):.1f} ms)",
            f"{len(link.errors)}" + (f" (first: {link.errors[0]})" if link.errors else ""),
            f"{link.trips}",
            f"{all_exhausts_open_count(pins)}",
        ))
    names = ("valid frames received", "longest gap between valid frames, device clock", "host request errors",
             "false vents: device heartbeat_trips", "false vents: all 8 exhausts opened together (pins)")
    rows.append(("", f"**{emulated.name}**", f"**{firmware.name}**"))
    for k, name in enumerate(names):
        rows.append((name, columns[0][k], columns[1][k]))
    return rows


def main() -> None:
    hardware = load_hardware_config()
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=600.0, help="soak duration, s of wall time (default 600)")
    parser.add_argument("--load", type=int, default=2, help="busy-loop processes (default 2)")
    parser.add_argument("--heartbeat-s", type=float, default=hardware.serial.heartbeat_interval_s,
                        help="host heartbeat period, s (default: config/hardware.yaml)")
    parser.add_argument("--heartbeat-ms", type=int, default=hardware.limits.heartbeat_ms,
                        help="firmware watchdog timeout, ms (default: config/hardware.yaml)")
    args = parser.parse_args()
    if args.seconds <= 0 or args.load < 0 or args.heartbeat_s <= 0:
        parser.error("--seconds and --heartbeat-s must be > 0, --load >= 0")
    rows = soak(args.seconds, args.load, args.heartbeat_s, args.heartbeat_ms)
    print("| quantity | | |\n|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
