"""Closed-loop inflation when a chamber has a pressure sensor (the paper's future work, Sec. 6).

:class:`HysteresisController` is pure: ``step(p)`` returns the valve action for a reading.
It inflates while below ``target - band`` until the reading reaches ``target``, exhausts
while above ``target + band`` until it falls to ``target``, and holds in between, so a
noisy reading near the target does not chatter the valves. :func:`inflate_closed_loop`
drives one chamber of a :class:`~pneu_ros.actuate.client.ValveArrayClient` with short pulses
and the device's STATUS pressures; every pulse still passes the firmware's interlocks.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from ..errors import HardwareError, InputError
from .client import ValveArrayClient
from .hardware import ClosedLoopParams, SensorParams


class HysteresisController:
    """Bang-bang with hysteresis around ``target`` (Pa), band ``band`` (Pa) > 0."""

    def __init__(self, target: float, band: float) -> None:
        if band <= 0:
            raise InputError(f"closed_loop.hysteresis_pa: must be > 0, got {band!r}")
        self.target = target
        self.band = band
        self.mode = "hold"

    def step(self, pressure: float) -> str:
        """"inflate" | "exhaust" | "hold" for the reading ``pressure`` (Pa)."""
        if self.mode == "inflate" and pressure >= self.target:
            self.mode = "hold"
        elif self.mode == "exhaust" and pressure <= self.target:
            self.mode = "hold"
        if self.mode == "hold":
            if pressure < self.target - self.band:
                self.mode = "inflate"
            elif pressure > self.target + self.band:
                self.mode = "exhaust"
        return self.mode


def read_sensor(client: ValveArrayClient, chamber: int, sensor: SensorParams) -> float:
    """The chamber's pressure (Pa gauge) from a STATUS request; HardwareError without a sensor,
    or when the reading cannot come from a connected one (see :meth:`SensorParams.plausible`)."""
    raw = client.status().chambers[chamber].pressure_raw
    if raw is None:
        raise HardwareError(f"chamber {chamber} has no pressure sensor")
    if not sensor.plausible(raw):
        raise HardwareError(f"chamber {chamber}: pressure sensor reads {raw} counts, outside "
                            f"[{sensor.offset_counts - sensor.ZERO_MARGIN_COUNTS:.0f}, {sensor.ADC_TOP}) "
                            f"(disconnected or shorted?)")
    return sensor.to_pascal(raw)


def inflate_closed_loop(client: ValveArrayClient, chamber: int, target: float, params: ClosedLoopParams,
                        read_pressure: Callable[[], float], clock: Callable[[], float] = time.monotonic,
                        wait: Callable[[float], None] = time.sleep) -> float:
    """Pulse until the sensed pressure settles within the band; returns the last reading (Pa).

    Pulses are at most ``params.step_ms``; once a pulse has shown the chamber's rate (Pa/ms),
    the next one is sized to 80 % of the remaining error, so the loop converges instead of
    overshooting around a narrow band. ``read_pressure`` gives the present reading,
    ``wait(s)`` lets a pulse run its course. HardwareError after ``params.timeout_s``.
    """
    controller = HysteresisController(target, params.hysteresis_pa)
    deadline = clock() + params.timeout_s
    rates: dict[str, float] = {}
    previous: tuple[str, float, int] | None = None
    while True:
        pressure = read_pressure()
        if previous is not None:
            kind, before, ms = previous
            change = abs(pressure - before)
            if change > 0:
                rates[kind] = change / ms
        action = controller.step(pressure)
        if action == "hold":
            client.pulse(chamber, "hold", 0)
            return pressure
        if clock() > deadline:
            client.pulse(chamber, "hold", 0)
            raise HardwareError(f"chamber {chamber}: closed loop did not reach {target:.0f} Pa in "
                                f"{params.timeout_s} s (last {pressure:.0f} Pa)")
        ms = params.step_ms
        if action in rates:
            ms = int(min(max(round(0.8 * abs(target - pressure) / rates[action]), 1), params.step_ms))
        client.pulse(chamber, action, ms)
        previous = (action, pressure, ms)
        wait(ms / 1000.0)
