"""Sensed chamber pressures from the emulator's STATUS answers, and gauge -> absolute."""

from __future__ import annotations

import pytest

from pneu_ros.actuate.client import ValveArrayClient
from pneu_ros.actuate.emulator import DeviceEmulator
from pneu_ros.actuate.hardware import SensorParams
from pneu_ros.actuate.sensing import (
    STANDARD_ATMOSPHERE_PA,
    SensedPressures,
    absolute_pressure,
    sensed_pressures,
)
from pneu_ros.actuate.transport import EmulatorTransport, ManualClock
from pneu_ros.errors import InputError


def status_with(sensor_mask: int, counts: dict[int, int]):
    """One STATUS answer of an emulated board with sensors on ``sensor_mask`` reading ``counts``."""
    emulator = DeviceEmulator(n_chambers=4, sensor_mask=sensor_mask, sensor=lambda chamber, _now_us: counts[chamber])
    client = ValveArrayClient(EmulatorTransport(emulator, ManualClock()))
    client.connect()
    return client.status()


def test_only_chambers_with_a_plausible_sensor_reading_are_reported():
    sensor = SensorParams()
    # chamber 0: 300 counts; chamber 1: no sensor; chamber 2: 0 counts (a broken wire); chamber 3: sensor
    status = status_with(0b1101, {0: 300, 2: 0, 3: 102})
    sensed = sensed_pressures(status, sensor, n_chambers=4)
    assert sensed.gauge == {0: pytest.approx((300 - 102.4) * 122.0703125), 3: pytest.approx(-0.4 * 122.0703125)}
    assert sensed.implausible == {2: 0}
    # The design has two chambers: channels 2 and 3 belong to none and are not reported.
    assert sensed_pressures(status, sensor, n_chambers=2) == SensedPressures(
        gauge={0: pytest.approx((300 - 102.4) * 122.0703125)}, implausible={})


def test_no_sensor_reports_nothing():
    sensed = sensed_pressures(status_with(0, {}), SensorParams(), n_chambers=4)
    assert sensed.gauge == {} and sensed.implausible == {}


def test_absolute_is_gauge_plus_atmospheric():
    assert absolute_pressure(20e3) == 20e3 + STANDARD_ATMOSPHERE_PA == 121325.0
    assert absolute_pressure(-50.0, 95e3) == 94950.0
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(InputError, match="atmospheric_pressure: must be a finite pressure > 0 Pa"):
            absolute_pressure(1.0, bad)
