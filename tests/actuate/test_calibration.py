"""Calibration fitting from inflation CSVs, through the library and `pneu calibrate`."""

from __future__ import annotations

import numpy as np
import pytest

from pneu_ros.actuate.calibration import (
    fit_calibration,
    read_inflation_csv,
    model_inflation_curve,
    write_inflation_csv,
)
from pneu_ros.actuate.hardware import load_calibration, load_hardware_config
from pneu_ros.actuate.model import CalibrationParams
from pneu_ros.cli.main import main
from pneu_ros.errors import InputError

TRUE = CalibrationParams(sonic_conductance=3.2e-9, critical_pressure_ratio=0.35, dead_volume=4e-6,
                         supply_pressure=60e3, valve_dead_time=0.008)


def _curves(tmp_path, n=3, noise=100.0):
    curve = load_hardware_config().chamber.curve()
    paths = []
    for seed in range(n):
        times = np.linspace(0.0, 0.5, 126)
        path = tmp_path / f"inflation_{seed}.csv"
        write_inflation_csv(path, model_inflation_curve(times, curve, TRUE, noise_pa=noise, seed=seed))
        paths.append(path)
    return paths, curve


def test_fit_recovers_parameters(tmp_path):
    paths, curve = _curves(tmp_path)
    fit = fit_calibration([read_inflation_csv(p) for p in paths], curve)
    prm = fit.params
    assert prm.sonic_conductance == pytest.approx(TRUE.sonic_conductance, rel=0.03)
    assert prm.supply_pressure == pytest.approx(TRUE.supply_pressure, rel=0.01)
    assert prm.valve_dead_time == pytest.approx(TRUE.valve_dead_time, abs=1e-3)
    assert prm.critical_pressure_ratio == pytest.approx(TRUE.critical_pressure_ratio, abs=0.1)
    assert fit.rms_pa < 130.0  # the noise is 100 Pa


def test_cli_writes_yaml(tmp_path, capsys):
    paths, _ = _curves(tmp_path, n=2)
    out = tmp_path / "calibration.yaml"
    assert main(["calibrate", *map(str, paths), "-o", str(out)]) == 0
    prm = load_calibration(out)
    assert prm.sonic_conductance == pytest.approx(TRUE.sonic_conductance, rel=0.05)
    assert "rms" in capsys.readouterr().out


def test_bad_csv(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,p\n0,0\n")
    with pytest.raises(InputError, match="header 'time_s,pressure_pa'"):
        read_inflation_csv(bad)
    bad.write_text("time_s,pressure_pa\n0,0\n0.1,x\n")
    with pytest.raises(InputError, match=r"bad.csv:3: expected two numbers"):
        read_inflation_csv(bad)
    bad.write_text("time_s,pressure_pa\n" + "".join(f"{0.1 * (5 - i)},{i}\n" for i in range(6)))
    with pytest.raises(InputError, match="strictly increasing"):
        read_inflation_csv(bad)
    assert main(["calibrate", str(tmp_path / "missing.csv"), "-o", str(tmp_path / "c.yaml")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert not (tmp_path / "c.yaml").exists()
