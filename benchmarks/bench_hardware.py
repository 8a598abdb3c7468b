"""Hardware bridge figures: firmware pin timing in simavr, heartbeat vent, model accuracy.

    .venv/bin/python benchmarks/bench_hardware.py

Prints one table (markdown). Times marked "sim" are on the simulated clock of the firmware.
"""

from __future__ import annotations

import time

import numpy as np

from pneu_ros.actuate.calibration import fit_calibration, model_inflation_curve
from pneu_ros.actuate.client import ValveArrayClient
from pneu_ros.actuate.model import (CalibrationParams, InflationModel, PressureObserver, integrate_pressure,
                                    synthetic_volume_curve)
from pneu_ros.actuate.protocol import Limits, MessageType, PulseCommand, encode_frame
from pneu_ros.actuate.simulator import FirmwareSimulator, open_intervals
from pneu_ros.actuate.transport import SerialTransport


def firmware_rows() -> list[tuple[str, str, str]]:
    limits = Limits(heartbeat_ms=300, min_off_ms=20)
    sim = FirmwareSimulator().start()
    client = ValveArrayClient(SerialTransport(sim.pty_path), limits=limits)
    rows = []
    try:
        client.connect()
        client.wait_vented(timeout_s=20.0)  # no inflate until the boot vent has run full_vent_ms
        rtt = []
        for _ in range(50):
            t = time.perf_counter()
            client.heartbeat()
            rtt.append(time.perf_counter() - t)
        rows.append(("HEARTBEAT round trip (wall, 115200 baud pty)", "-", f"median {1e3 * np.median(rtt):.2f} ms"))
        commanded = [1, 5, 20, 50, 123, 250, 400, 777]
        client.command([PulseCommand(c, "inflate", ms) for c, ms in enumerate(commanded)])
        target = sim.sim_time_ms() + 900
        while sim.sim_time_ms() < target:
            time.sleep(0.08)
            client.heartbeat()
        time.sleep(0.05)
        ev = sim.pin_events()
        errors = [abs((b - a) - ms) for c, ms in enumerate(commanded) for a, b in open_intervals(ev, f"c{c}_inflate")]
        rows.append(("pulse duration error, 8 chambers at once (sim)", "<= 1.1 ms", f"max {max(errors) * 1e3:.0f} us"))
        # STATUS (two ADC reads, a 75-byte reply) is the longest frame to handle: pulses end
        # while one is being handled. 10 rounds of 8 pulses, polled throughout.
        rng = np.random.default_rng(7)
        polled_errors = []
        for _ in range(10):
            durations = [int(ms) for ms in rng.integers(5, 150, size=8)]
            start = sim.sim_time_ms()
            client.command([PulseCommand(c, "inflate", ms) for c, ms in enumerate(durations)])
            while sim.sim_time_ms() < start + max(durations) + 60.0:
                client.status()
            time.sleep(0.05)
            ev = sim.pin_events()
            for c, ms in enumerate(durations):
                a, b = [iv for iv in open_intervals(ev, f"c{c}_inflate") if iv[0] > start][0]
                polled_errors.append(abs((b - a) - ms))
        rows.append(("pulse duration error, 8 chambers, STATUS polled throughout (sim)", "<= 1.1 ms",
                     f"max {max(polled_errors) * 1e3:.0f} us"))
        client.command([PulseCommand(0, "inflate", 1000)])
        sim.wait_sim_time(sim.sim_time_ms() + limits.heartbeat_ms + 100)
        time.sleep(0.05)
        ev = sim.pin_events()
        [(_, closed)] = open_intervals(ev, "c0_inflate")[-1:]
        last_frame = sim.rx_frame_times()[-1]  # the delimiter of the last frame entered the UART
        latency = closed - last_frame - limits.heartbeat_ms
        rows.append(("heartbeat loss to inflation closed, beyond heartbeat_ms (sim)", "within configured",
                     f"{latency * 1e3:.0f} us late"))
        client.hello()
        frames = [encode_frame(k & 0xFF, MessageType.PULSE, bytes([k % 8, 2, 30, 0])) for k in range(2000)]
        t0, s0 = time.perf_counter(), sim.sim_time_ms()
        got = 0
        for i in range(0, len(frames), 100):
            client.transport.write_raw(b"".join(frames[i:i + 100]))
            while got < i + 100:
                got += len(client.transport.unsolicited(timeout=1.0))
        rows.append(("frame throughput in bursts (sim / wall)", "-",
                     f"{len(frames) / ((sim.sim_time_ms() - s0) / 1e3):.0f} / "
                     f"{len(frames) / (time.perf_counter() - t0):.0f} frames/s"))
    finally:
        client.close()
        sim.cleanup()
    return rows


def model_rows() -> list[tuple[str, str, str]]:
    curve, prm = synthetic_volume_curve(), CalibrationParams()
    model = InflationModel(curve, prm, n_chambers=1, max_pulse_ms=2000, full_vent_ms=1500)
    worst = 0.0
    for target in np.linspace(2e3, 48e3, 24):
        obs = PressureObserver(model)
        ms = model.durations([target], obs.state)[0, 0]
        p = float(integrate_pressure(0.0, "inflate", ms / 1000.0, curve, prm))
        worst = max(worst, abs(p - target) / target)
    rows = [("open-loop target error, 2..48 kPa from 0, 1 ms quantized", "<= 3 %", f"max {100 * worst:.2f} %")]
    true = CalibrationParams(sonic_conductance=3.2e-9, critical_pressure_ratio=0.35, dead_volume=4e-6,
                             supply_pressure=60e3, valve_dead_time=0.008)
    curves = [model_inflation_curve(np.linspace(0, 0.5, 126), curve, true, noise_pa=100, seed=s) for s in range(3)]
    t = time.perf_counter()
    fit = fit_calibration(curves, curve).params
    rows.append(("calibration fit, 3 curves, 100 Pa noise", "-",
                 f"C {100 * (fit.sonic_conductance / true.sonic_conductance - 1):+.1f} %, "
                 f"p_s {100 * (fit.supply_pressure / true.supply_pressure - 1):+.2f} %, "
                 f"dead time {1e3 * (fit.valve_dead_time - true.valve_dead_time):+.2f} ms, "
                 f"{time.perf_counter() - t:.2f} s"))
    return rows


if __name__ == "__main__":
    print("| quantity | target | measured |\n|---|---|---|")
    for row in model_rows() + firmware_rows():
        print("| " + " | ".join(row) + " |")
