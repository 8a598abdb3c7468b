"""config/hardware.yaml and config/calibration.yaml equal their dataclasses' defaults."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from pneu_ros.actuate.hardware import (
    ChamberVolumeParams,
    ClosedLoopParams,
    SensorParams,
    SerialParams,
    load_calibration,
    load_hardware_config,
    write_calibration,
)
from pneu_ros.actuate.model import CalibrationParams
from pneu_ros.actuate.protocol import Limits
from pneu_ros.config import config_path
from pneu_ros.errors import InputError


def test_hardware_yaml_equals_defaults():
    cfg = load_hardware_config()
    assert cfg.serial == SerialParams()
    assert cfg.limits == Limits()
    assert cfg.sensor == SensorParams()
    assert cfg.closed_loop == ClosedLoopParams()
    assert cfg.chamber == ChamberVolumeParams()


def test_calibration_yaml_equals_defaults():
    assert load_calibration() == CalibrationParams()


def _write(tmp_path, mutate):
    data = yaml.safe_load(config_path("hardware.yaml").read_text())
    mutate(data)
    path = tmp_path / "hardware.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d["limits"].update(min_off_ms=0), r"limits.min_off_ms: 0 is outside"),
    (lambda d: d["limits"].update(heartbeat_ms="1s"), r"limits.heartbeat_ms: expected int"),
    (lambda d: d["limits"].update(disable=True), r"unknown key\(s\) disable"),
    (lambda d: d["pins"].update(c0_inflate=9), "differ from firmware/pinmap.h"),
    (lambda d: d.update(extra={}), r"unknown section\(s\) extra"),
    (lambda d: d["serial"].update(timeout_s="fast"), "serial.timeout_s: expected float"),
    # 0.09 s is more than a third of the 250 ms watchdog: one late beat would vent.
    (lambda d: d["serial"].update(heartbeat_interval_s=0.09),
     r"heartbeat_interval_s 0.09 s must be > 0 and at most a third"),
    (lambda d: d["serial"].update(heartbeat_interval_s=0.0),
     r"hardware.yaml: serial.heartbeat_interval_s: must be > 0"),
    (lambda d: d["serial"].update(timeout_s=-1.0), r"hardware.yaml: serial.timeout_s: must be > 0"),
    (lambda d: d["limits"].update(heartbeat_ms=200), r"a third of limits.heartbeat_ms 200"),
])
def test_bad_hardware_yaml(tmp_path, mutate, match):
    with pytest.raises(InputError, match=match):
        load_hardware_config(_write(tmp_path, mutate))


def test_calibration_round_trip_and_errors(tmp_path):
    params = dataclasses.replace(CalibrationParams(), sonic_conductance=3.5e-9, process="adiabatic")
    write_calibration(tmp_path / "cal.yaml", params, fit={"rms_pa": 1.0})
    assert load_calibration(tmp_path / "cal.yaml") == params
    (tmp_path / "bad.yaml").write_text("calibration:\n  critical_pressure_ratio: 1.5\n")
    with pytest.raises(InputError, match="critical_pressure_ratio: must be in"):
        load_calibration(tmp_path / "bad.yaml")
    (tmp_path / "none.yaml").write_text("other: {}\n")
    with pytest.raises(InputError, match="no 'calibration' section"):
        load_calibration(tmp_path / "none.yaml")


@pytest.mark.parametrize(("section", "values", "match"), [
    ("closed_loop", {"hysteresis_pa": 0.0}, "closed_loop.hysteresis_pa: must be > 0"),
    ("closed_loop", {"step_ms": 0}, "closed_loop.step_ms: must be >= 1"),
    ("chamber", {"rest_volume": -1e-6}, "chamber.rest_volume: must be > 0"),
    ("chamber", {"inflated_volume": 1e-5}, "chamber.inflated_volume: must exceed rest_volume"),
])
def test_closed_loop_and_stand_in_chamber_are_range_checked(tmp_path, section, values, match):
    with pytest.raises(InputError, match=match):
        load_hardware_config(_write(tmp_path, lambda d: d[section].update(values)))
