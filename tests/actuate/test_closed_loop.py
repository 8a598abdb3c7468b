"""Closed-loop inflation with a sensor: hysteresis, and a loop through the emulator and a plant."""

from __future__ import annotations

import pytest

from pneu_ros.actuate.client import ValveArrayClient
from pneu_ros.actuate.closed_loop import HysteresisController, inflate_closed_loop, read_sensor
from pneu_ros.actuate.emulator import DeviceEmulator
from pneu_ros.actuate.hardware import ClosedLoopParams, SensorParams
from pneu_ros.actuate.model import CalibrationParams, integrate_pressure, synthetic_volume_curve
from pneu_ros.actuate.transport import EmulatorTransport, ManualClock
from pneu_ros.errors import HardwareError, InputError


def test_hysteresis_does_not_chatter():
    ctl = HysteresisController(10_000.0, 500.0)
    assert [ctl.step(p) for p in (9_000, 9_800, 10_100, 9_700, 9_400, 10_000, 10_400, 10_600, 10_200, 9_990)] == [
        "inflate", "inflate", "hold", "hold", "inflate", "hold", "hold", "exhaust", "exhaust", "hold"]
    with pytest.raises(InputError, match="hysteresis_pa: must be > 0"):
        HysteresisController(1.0, 0.0)


class Plant:
    """Chamber 0's pressure, integrated from the emulator's valve pin log."""

    def __init__(self, emulator: DeviceEmulator) -> None:
        self.emulator, self.p, self.t_ms, self.seen = emulator, 0.0, 0.0, 0
        self.curve, self.params = synthetic_volume_curve(), CalibrationParams(valve_dead_time=0.0)
        self.valves = {"c0_inflate": 0, "c0_exhaust": 0}

    def pressure(self, now_us: int) -> float:
        events = self.emulator.pin_log
        for t, pin, value in events[self.seen:] + [(now_us / 1000.0, None, None)]:
            open_kind = "inflate" if self.valves["c0_inflate"] else "exhaust" if self.valves["c0_exhaust"] else None
            if open_kind and t > self.t_ms:
                self.p = float(integrate_pressure(self.p, open_kind, (t - self.t_ms) / 1000.0, self.curve, self.params,
                                        dead_time=False))
            self.t_ms = max(self.t_ms, t)
            if pin in self.valves:
                self.valves[pin] = value
        self.seen = len(events)
        return self.p


def test_closed_loop_reaches_target_through_emulator():
    sensor = SensorParams()
    clock = ManualClock()
    emulator = DeviceEmulator()
    plant = Plant(emulator)
    emulator.sensor = lambda chamber, now_us: sensor.to_counts(plant.pressure(now_us))
    transport = EmulatorTransport(emulator, clock)
    client = ValveArrayClient(transport)
    client.connect()

    def wait(seconds):
        clock.advance(seconds + 0.005)
        transport.advance()

    for _ in range(4):  # the boot vent holds off inflates until it has run full_vent_ms (1.5 s)
        wait(0.4)
        client.heartbeat()
    client.pulse(0, "hold", 0)

    params = ClosedLoopParams()
    for target in (30e3, 18e3, 42e3):
        last = inflate_closed_loop(client, 0, target, params, lambda: read_sensor(client, 0, sensor),
                                   clock=clock, wait=wait)
        assert abs(last - target) <= params.hysteresis_pa
        assert abs(plant.pressure(transport.now_us()) - target) <= params.hysteresis_pa + sensor.pa_per_count
    with pytest.raises(HardwareError, match="no pressure sensor"):
        read_sensor(client, 5, sensor)


@pytest.mark.parametrize("raw", [0, 60, 1023])
def test_an_implausible_sensor_reading_is_refused(raw):
    """A broken wire reads 0 (-12.5 kPa) or the ADC's top: the closed loop would inflate on it."""
    emulator = DeviceEmulator(sensor=lambda chamber, now_us: raw)
    client = ValveArrayClient(EmulatorTransport(emulator, ManualClock()))
    client.connect()
    with pytest.raises(HardwareError, match=f"reads {raw} counts.*disconnected"):
        read_sensor(client, 0, SensorParams())
    assert SensorParams().plausible(102) and SensorParams().plausible(1022)


def test_sensor_parameters_are_checked():
    with pytest.raises(InputError, match="sensor.pa_per_count"):
        SensorParams(pa_per_count=0.0)
    with pytest.raises(InputError, match="sensor.offset_counts"):
        SensorParams(offset_counts=2000)
