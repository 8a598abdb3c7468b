"""Sensed chamber pressures from a STATUS answer, and gauge pressure as absolute pressure.

The valve array reports a raw ADC count per chamber that has a pressure sensor (HELLO's
``sensor_mask``; STATUS carries ``pressure_raw`` None for a chamber without one).
:func:`sensed_pressures` turns the counts into gauge pressures (Pa) with the hardware file's
:class:`~pneu_ros.actuate.hardware.SensorParams`, and keeps apart the readings that cannot
come from a connected sensor, so that nothing is reported for them. The sensors are gauge
sensors (0 Pa = the room's pressure); :func:`absolute_pressure` adds the atmospheric pressure
for consumers that expect absolute pressure, such as sensor_msgs/FluidPressure.
"""

from __future__ import annotations

import dataclasses
import math

from ..errors import InputError
from .hardware import SensorParams
from .protocol import DeviceStatus

#: The standard atmosphere (ISO 2533), Pa: the default when the room's pressure is not measured.
STANDARD_ATMOSPHERE_PA = 101325.0


@dataclasses.dataclass(frozen=True)
class SensedPressures:
    """What one STATUS answer says about the sensors of the first ``n_chambers`` chambers.

    ``gauge``: chamber index -> gauge pressure (Pa) for each chamber whose sensor gave a
    plausible reading. ``implausible``: chamber index -> raw ADC count for each sensor whose
    reading cannot come from a connected sensor (a broken wire or a short, see
    :meth:`SensorParams.plausible`). Chambers without a sensor are in neither.
    """

    gauge: dict[int, float]
    implausible: dict[int, int]


def sensed_pressures(status: DeviceStatus, sensor: SensorParams, n_chambers: int) -> SensedPressures:
    """The sensed gauge pressures (Pa) of chambers ``0 .. n_chambers-1`` in ``status``.

    Channels past the design's ``n_chambers`` (the board may have more valves than the design
    has chambers) are not reported: they belong to no chamber.
    """
    gauge: dict[int, float] = {}
    implausible: dict[int, int] = {}
    for index, chamber in enumerate(status.chambers[:max(n_chambers, 0)]):
        raw = chamber.pressure_raw
        if raw is None:
            continue  # no sensor on this chamber: nothing to report, nothing invented
        if sensor.plausible(raw):
            gauge[index] = sensor.to_pascal(raw)
        else:
            implausible[index] = raw
    return SensedPressures(gauge, implausible)


def absolute_pressure(gauge_pa: float, atmospheric_pa: float = STANDARD_ATMOSPHERE_PA) -> float:
    """Absolute pressure (Pa) of a gauge reading (Pa): ``gauge_pa + atmospheric_pa``.

    A gauge sensor measures against the room, so this is only as exact as ``atmospheric_pa``
    (1 kPa of weather or about 80 m of altitude off the standard atmosphere, for instance).
    """
    if not (math.isfinite(atmospheric_pa) and atmospheric_pa > 0):
        raise InputError(f"atmospheric_pressure: must be a finite pressure > 0 Pa, got {atmospheric_pa!r}")
    return float(gauge_pa) + float(atmospheric_pa)
