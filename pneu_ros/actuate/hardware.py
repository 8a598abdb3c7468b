"""config/hardware.yaml and config/calibration.yaml as typed, validated parameters.

Sections of hardware.yaml: ``serial`` (:class:`SerialParams`), ``limits``
(:class:`~pneu_ros.actuate.protocol.Limits`, bounded by firmware/limits.h), ``pins`` (names
to Arduino pins; must equal firmware/pinmap.h), ``sensor`` (:class:`SensorParams`),
``closed_loop`` (:class:`ClosedLoopParams`), ``chamber`` (:class:`ChamberVolumeParams`, the
stand-in V(p) curve until the FEM design supplies one) and ``calibration_file``.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import yaml

from ..atomic import write_text_atomic
from ..config import build_params, config_path, load_yaml
from ..errors import InputError
from .model import CalibrationParams, VolumeCurve, synthetic_volume_curve
from .protocol import Limits, read_pin_map


@dataclasses.dataclass(frozen=True)
class SerialParams:
    """Serial link: baud rate, per-attempt timeout (s), retransmissions, reopen backoff (s),
    settle time after opening a real board (s; its bootloader runs after the DTR reset) and
    the host's heartbeat period (s; at most a third of limits.heartbeat_ms, checked on load).

    0.08 s against the 250 ms watchdog: three beats per timeout, so a beat that the host's
    scheduler holds back by up to 170 ms still arrives in time (benchmarks/bench_link_soak.py
    measures the gaps under CPU load).
    """

    baudrate: int = 115200
    timeout_s: float = 0.25
    retries: int = 3
    reconnect_attempts: int = 5
    backoff_s: float = 0.1
    backoff_max_s: float = 2.0
    open_settle_s: float = 2.0
    heartbeat_interval_s: float = 0.08

    def __post_init__(self) -> None:
        from ..config import check_ranges

        check_ranges(self, "serial", positive=("baudrate", "timeout_s", "heartbeat_interval_s"),
                     non_negative=("retries", "reconnect_attempts", "backoff_s", "backoff_max_s", "open_settle_s"))


def serial_settings(serial: SerialParams, baudrate: int = 0, timeout_s: float = 0.0, retries: int = -1,
                    heartbeat_interval_s: float = 0.0) -> SerialParams:
    """``serial`` (hardware.yaml's) with what a caller sets, such as valve_driver_node's
    parameters of the same names; 0 (-1 for ``retries``) keeps the file's value.

    >>> serial_settings(SerialParams(), baudrate=57600).baudrate, serial_settings(SerialParams()).timeout_s
    (57600, 0.25)
    """
    return dataclasses.replace(
        serial, baudrate=baudrate or serial.baudrate, timeout_s=timeout_s or serial.timeout_s,
        retries=serial.retries if retries == -1 else retries,
        heartbeat_interval_s=heartbeat_interval_s or serial.heartbeat_interval_s)


@dataclasses.dataclass(frozen=True)
class SensorParams:
    """Analog pressure sensor: p (Pa gauge) = (counts - offset_counts) * pa_per_count.

    Defaults: a 0..100 kPa ratiometric sensor (0.5..4.5 V) on the Uno's 10-bit ADC.
    """

    offset_counts: float = 102.4
    pa_per_count: float = 122.0703125

    # A ratiometric sensor never reads far below its zero, nor at the ADC's top, while it works:
    # such a reading is a broken wire, and a closed loop trusting it would inflate to its timeout.
    ZERO_MARGIN_COUNTS = 20
    ADC_TOP = 1023

    def __post_init__(self) -> None:
        if not self.pa_per_count > 0:
            raise InputError(f"sensor.pa_per_count: must be > 0, got {self.pa_per_count}")
        if not 0 <= self.offset_counts < self.ADC_TOP:
            raise InputError(f"sensor.offset_counts: must lie in [0, {self.ADC_TOP}), got {self.offset_counts}")

    def plausible(self, counts: int) -> bool:
        """Whether a raw ADC reading can come from a connected sensor."""
        return self.offset_counts - self.ZERO_MARGIN_COUNTS <= counts < self.ADC_TOP

    def to_pascal(self, counts: int) -> float:
        return (counts - self.offset_counts) * self.pa_per_count

    def to_counts(self, pressure: float) -> int:
        return int(round(min(max(pressure / self.pa_per_count + self.offset_counts, 0), 1023)))


@dataclasses.dataclass(frozen=True)
class ClosedLoopParams:
    """Closed-loop inflation with a sensor: band (Pa) of the hysteresis, pulse per step (ms),
    give-up time (s)."""

    hysteresis_pa: float = 500.0
    step_ms: int = 15
    timeout_s: float = 10.0

    def __post_init__(self) -> None:
        from ..config import check_ranges

        check_ranges(self, "closed_loop", positive=("hysteresis_pa", "timeout_s"), at_least_one=("step_ms",))


@dataclasses.dataclass(frozen=True)
class ChamberVolumeParams:
    """Stand-in V(p) of each chamber (m^3, Pa) until the FEM design provides its own curve."""

    rest_volume: float = 20e-6
    inflated_volume: float = 45e-6
    half_pressure: float = 25e3
    max_pressure: float = 150e3

    def __post_init__(self) -> None:
        from ..config import check_ranges

        check_ranges(self, "chamber", positive=("rest_volume", "inflated_volume", "half_pressure", "max_pressure"))
        if not self.inflated_volume > self.rest_volume:
            raise InputError(f"chamber.inflated_volume: must exceed rest_volume {self.rest_volume}, "
                             f"got {self.inflated_volume}")

    def curve(self) -> VolumeCurve:
        return synthetic_volume_curve(self.rest_volume, self.inflated_volume, self.half_pressure, self.max_pressure)


@dataclasses.dataclass(frozen=True)
class HardwareConfig:
    serial: SerialParams
    limits: Limits
    pins: dict[str, int]
    sensor: SensorParams
    closed_loop: ClosedLoopParams
    chamber: ChamberVolumeParams
    calibration_file: str = "calibration.yaml"


_SECTIONS = ("serial", "limits", "pins", "sensor", "closed_loop", "chamber", "calibration_file")


def load_hardware_config(path: str | os.PathLike[str] | None = None) -> HardwareConfig:
    """Read hardware.yaml (default: the shipped one) strictly; pins must match firmware/pinmap.h."""
    p = Path(path) if path is not None else config_path("hardware.yaml")
    data = load_yaml(p)
    unknown = sorted(set(data) - set(_SECTIONS))
    if unknown:
        raise InputError(f"{p}: unknown section(s) {', '.join(unknown)}")
    limits_values = dict(data.get("limits") or {})
    try:
        limits = build_params(Limits, limits_values, "limits")
    except TypeError as exc:
        raise InputError(f"{p}: limits: {exc}") from None
    pins = {str(k): v for k, v in (data.get("pins") or {}).items()}
    firmware_pins = read_pin_map()
    if pins != firmware_pins:
        raise InputError(f"{p}: pins {pins} differ from firmware/pinmap.h {firmware_pins}")
    try:
        serial = build_params(SerialParams, data.get("serial"), "serial")
    except InputError as exc:
        raise InputError(f"{p}: {exc}") from None
    # The same rule as valve_driver_node's heartbeat_interval_s: one late beat must not vent.
    if not 0 < serial.heartbeat_interval_s * 1000.0 <= limits.heartbeat_ms / 3.0:
        raise InputError(f"{p}: serial.heartbeat_interval_s {serial.heartbeat_interval_s} s must be > 0 and at most "
                         f"a third of limits.heartbeat_ms {limits.heartbeat_ms}: "
                         "one late beat would vent every chamber")
    return HardwareConfig(
        serial=serial,
        limits=limits,
        pins=pins,
        sensor=build_params(SensorParams, data.get("sensor"), "sensor"),
        closed_loop=build_params(ClosedLoopParams, data.get("closed_loop"), "closed_loop"),
        chamber=build_params(ChamberVolumeParams, data.get("chamber"), "chamber"),
        calibration_file=str(data.get("calibration_file", "calibration.yaml")),
    )


def calibration_file_of(hardware_file: str | None, calibration_file: str | None) -> str:
    """The calibration YAML a valve driver reads: ``calibration_file`` if given, else the one the
    hardware file (default config/hardware.yaml) names, beside it."""
    if calibration_file:
        return str(calibration_file)
    folder = Path(hardware_file).parent if hardware_file else config_path("hardware.yaml").parent
    return str(folder / load_hardware_config(hardware_file).calibration_file)


def load_calibration(path: str | os.PathLike[str] | None = None) -> CalibrationParams:
    """The ``calibration`` section of calibration.yaml (default: the shipped one)."""
    p = Path(path) if path is not None else config_path("calibration.yaml")
    data = load_yaml(p)
    if "calibration" not in data:
        raise InputError(f"{p}: no 'calibration' section")
    return build_params(CalibrationParams, data["calibration"], "calibration")


def write_calibration(path: str | os.PathLike[str], params: CalibrationParams,
                      fit: dict[str, Any] | None = None) -> None:
    """Write calibration.yaml atomically: the parameters, and the fit report when given."""
    doc: dict[str, Any] = {"calibration": dataclasses.asdict(params)}
    if fit is not None:
        doc["fit"] = fit
    header = ("# Pneumatic calibration of the valve array (pneu calibrate). SI units: conductances m^3/(s Pa),\n"
              "# volumes m^3, pressures Pa gauge, times s, temperature K.\n")
    write_text_atomic(path, header + yaml.safe_dump(doc, sort_keys=False))
