"""Fit the pneumatic calibration to recorded inflation curves.

Input: CSV files of one inflation each, columns ``time_s,pressure_pa`` (a header line naming
them first), time 0 = the inflation valve commanded open, the valve held open for the whole
record, pressure gauge from a sensor or a gauge on the chamber. The fit adjusts the inflation
``sonic_conductance``, ``critical_pressure_ratio``, ``dead_volume``, ``supply_pressure`` and
``valve_dead_time`` of :class:`~pneu_ros.actuate.model.CalibrationParams` by least squares on
the pressure residuals, with the chamber's V(p) known (from the design). Conductance and
dead volume are fitted in log space (they span decades); the others keep physical bounds.
"""

from __future__ import annotations

import csv
import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import ConvergenceError, InputError
from .model import CalibrationParams, VolumeCurve, inflation_response, integrate_pressure


@dataclasses.dataclass(frozen=True)
class InflationCurve:
    """One recorded inflation: ``times (k,) s`` from the command, ``pressures (k,) Pa`` gauge."""

    times: NDArray[np.float64]
    pressures: NDArray[np.float64]
    source: str = ""


@dataclasses.dataclass(frozen=True)
class CalibrationFit:
    params: CalibrationParams
    rms_pa: float
    max_abs_pa: float
    n_points: int

    def report(self) -> dict[str, float | int]:
        return {"rms_pa": round(self.rms_pa, 3), "max_abs_pa": round(self.max_abs_pa, 3), "n_points": self.n_points}


def read_inflation_csv(path: str | os.PathLike[str]) -> InflationCurve:
    """Read one ``time_s,pressure_pa`` CSV; InputError naming the file and line on bad content."""
    from ..config import read_text_bounded

    p = Path(path)
    try:
        rows = list(csv.reader(read_text_bounded(p).splitlines()))
    except csv.Error as exc:
        raise InputError(f"{p}: not a CSV file ({exc})") from None
    if not rows or [c.strip() for c in rows[0]] != ["time_s", "pressure_pa"]:
        raise InputError(f"{p}: first line must be the header 'time_s,pressure_pa'")
    times, pressures = [], []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        try:
            t, pa = (float(v) for v in row)
        except ValueError:
            raise InputError(f"{p}:{lineno}: expected two numbers, got {','.join(row)!r}") from None
        times.append(t)
        pressures.append(pa)
    t_arr, p_arr = np.array(times), np.array(pressures)
    if len(t_arr) < 5:
        raise InputError(f"{p}: {len(t_arr)} samples, need at least 5")
    if not (np.all(np.isfinite(t_arr)) and np.all(np.isfinite(p_arr))) or np.any(np.diff(t_arr) <= 0) or t_arr[0] < 0:
        raise InputError(f"{p}: times must be finite, >= 0 and strictly increasing")
    return InflationCurve(t_arr, p_arr, str(p))


def write_inflation_csv(path: str | os.PathLike[str], curve: InflationCurve) -> None:
    from ..atomic import write_text_atomic

    lines = ["time_s,pressure_pa"] + [f"{t:.6f},{pa:.3f}" for t, pa in zip(curve.times, curve.pressures, strict=True)]
    write_text_atomic(path, "\n".join(lines) + "\n")


def model_inflation_curve(times: NDArray[np.float64], curve: VolumeCurve, params: CalibrationParams,
                             noise_pa: float = 0.0, seed: int = 0) -> InflationCurve:
    """A synthetic recording (valve held open from t = 0) for tests and demos, with Gaussian noise."""
    p = integrate_pressure(0.0, "inflate", float(times[-1]) + 1.0, curve, params, t_eval=times)
    rng = np.random.default_rng(seed)
    return InflationCurve(np.asarray(times, dtype=np.float64), p + rng.normal(0.0, noise_pa, size=p.shape), "synthetic")


_FIT_FIELDS = ("sonic_conductance", "critical_pressure_ratio", "dead_volume", "supply_pressure", "valve_dead_time")


def fit_calibration(curves: Sequence[InflationCurve], volume_curve: VolumeCurve,
                    initial: CalibrationParams = CalibrationParams()) -> CalibrationFit:
    """Least-squares fit of the five inflation parameters to the recorded curves."""
    from scipy.optimize import least_squares

    if not curves:
        raise InputError("calibration: no inflation curves given")
    p_top = max(float(np.max(c.pressures)) for c in curves)
    x0 = np.array([np.log(initial.sonic_conductance), initial.critical_pressure_ratio,
                   np.log(max(initial.dead_volume, 1e-8)), max(initial.supply_pressure, 1.05 * p_top),
                   initial.valve_dead_time])
    lower = np.array([np.log(1e-12), 0.05, np.log(1e-9), 0.8 * p_top, 0.0])
    upper = np.array([np.log(1e-6), 0.95, np.log(1e-3), 20.0 * p_top, 0.2])
    x0 = np.clip(x0, lower + 1e-9, upper - 1e-9)

    def params_of(x: NDArray[np.float64]) -> CalibrationParams:
        return dataclasses.replace(initial, sonic_conductance=float(np.exp(x[0])), critical_pressure_ratio=float(x[1]),
                                   dead_volume=float(np.exp(x[2])), supply_pressure=float(x[3]),
                                   valve_dead_time=float(x[4]))

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        prm = params_of(x)
        return np.concatenate([inflation_response(c.times, volume_curve, prm) - c.pressures for c in curves]) / p_top

    result = least_squares(residuals, x0, bounds=(lower, upper), x_scale=np.array([1.0, 0.1, 1.0, p_top, 0.01]),
                           xtol=1e-10, ftol=1e-12, max_nfev=400)
    if not result.success:
        raise ConvergenceError(f"calibration fit did not converge: {result.message}")
    r = result.fun * p_top
    return CalibrationFit(params_of(result.x), float(np.sqrt(np.mean(r ** 2))), float(np.max(np.abs(r))), len(r))
