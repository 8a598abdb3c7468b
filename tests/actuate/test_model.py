"""Inflation-time model against an independently integrated plant; observer; error paths."""

from __future__ import annotations

import numpy as np
import pytest

from pneu_ros.actuate.model import (
    P_ATM,
    R_AIR,
    RHO_ANR,
    T_ANR,
    CalibrationParams,
    InflationModel,
    PressureObserver,
    VolumeCurve,
    flow_time,
    inflation_response,
    integrate_pressure,
    synthetic_volume_curve,
)
from pneu_ros.errors import InputError, RefusedError

# The tank these tests were written for (the shipped calibration now says 200 kPa): their targets
# (35-60 kPa) sit near or above it, which is what they test.
TANK = 50e3


def plant_step(p0: float, kind: str, command_s: float, curve: VolumeCurve, prm: CalibrationParams,
               dt: float = 2e-4) -> float:
    """The plant, written out independently: explicit RK4 of the ISO 6358 orifice filling a
    compliant chamber (isothermal), the valve opening valve_dead_time after the command."""
    b = prm.critical_pressure_ratio
    grid = np.linspace(0.0, prm.supply_pressure, 4001)
    v_table, dv_table = curve.volume(grid), curve.compliance(grid)

    def mdot(p1: float, p2: float, c: float) -> float:
        r = p2 / p1
        psi = 1.0 if r <= b else max(0.0, 1.0 - ((r - b) / (1.0 - b)) ** 2) ** 0.5
        return c * RHO_ANR * p1 * (T_ANR / prm.temperature) ** 0.5 * psi

    def rate(p: float) -> float:
        pa = p + P_ATM
        flow = mdot(prm.supply_pressure + P_ATM, pa, prm.sonic_conductance) if kind == "inflate" \
            else -mdot(pa, P_ATM, prm.exhaust_conductance)
        v, dv = np.interp(p, grid, v_table), np.interp(p, grid, dv_table)
        return R_AIR * prm.temperature * flow / (v + prm.dead_volume + pa * dv)

    p, t = p0, prm.valve_dead_time
    while t < command_s - 1e-12:
        h = min(dt, command_s - t)
        k1 = rate(p)
        k2 = rate(p + 0.5 * h * k1)
        k3 = rate(p + 0.5 * h * k2)
        k4 = rate(p + h * k3)
        p = min(max(p + h * (k1 + 2 * k2 + 2 * k3 + k4) / 6.0, 0.0), prm.supply_pressure)
        t += h
    return p


def test_reaches_targets_within_3_percent_on_the_plant():
    curve = synthetic_volume_curve()  # 20 cm^3 at rest, 45 cm^3 inflated
    prm = CalibrationParams(supply_pressure=TANK)
    model = InflationModel(curve, prm, n_chambers=3, max_pulse_ms=2000, full_vent_ms=1500)
    observer = PressureObserver(model)
    plant = np.zeros(3)
    steps = [[30e3, 10e3, 45e3], [12e3, 25e3, 40e3], [0.0, 25e3, 20e3], [20e3, 2e3, 48e3]]
    for targets in steps:
        durations = model.durations(targets, observer.state)
        assert durations.shape == (3, 2) and durations.dtype == np.int64
        for c in range(3):
            inflate_ms, exhaust_ms = durations[c]
            assert inflate_ms == 0 or exhaust_ms == 0
            kind, ms = ("inflate", inflate_ms) if inflate_ms else ("exhaust", exhaust_ms)
            if ms:
                plant[c] = plant_step(plant[c], kind, ms / 1000.0, curve, prm)
                observer.commanded(c, kind, int(ms))
        for c, target in enumerate(targets):
            if target == 0.0:
                assert plant[c] < 0.01 * prm.supply_pressure  # a full vent
                assert observer.state.pressures[c] == 0.0  # and the observer re-zeroed
            else:
                assert abs(plant[c] - target) <= 0.03 * target, (targets, c, plant[c])


def test_quadrature_and_time_integration_agree():
    curve, prm = synthetic_volume_curve(), CalibrationParams(supply_pressure=TANK, process="adiabatic")
    t = flow_time(5e3, 35e3, curve, prm)
    after = float(integrate_pressure(5e3, "inflate", t + prm.valve_dead_time, curve, prm))
    assert after == pytest.approx(35e3, rel=1e-4)
    times = np.linspace(0, 0.4, 41)
    assert np.allclose(inflation_response(times, curve, prm),
                       integrate_pressure(0.0, "inflate", 1.0, curve, prm, t_eval=times), atol=5.0)
    # Adiabatic filling heats the gas: the pressure rises faster than isothermal.
    assert t < flow_time(5e3, 35e3, curve, CalibrationParams(supply_pressure=TANK))
    # Choked flow at first: the early rise is nearly linear in time.
    early = inflation_response(np.array([0.01, 0.02]), curve,
                               CalibrationParams(supply_pressure=TANK, valve_dead_time=0.0))
    assert early[1] / early[0] == pytest.approx(2.0, rel=0.1)


def test_volume_curve_callable_and_errors():
    curve = VolumeCurve.from_callable(lambda p: 30e-6 + 1e-10 * p, 100e3)
    assert float(curve.volume(50e3)) == pytest.approx(35e-6)
    assert float(curve.compliance(50e3)) == pytest.approx(1e-10)
    assert float(curve.volume(200e3)) == pytest.approx(50e-6)  # linear beyond the last sample
    with pytest.raises(InputError, match="start at 0 Pa"):
        VolumeCurve(np.array([1.0, 2.0]), np.array([1e-6, 2e-6]))
    with pytest.raises(InputError, match="non-decreasing"):
        VolumeCurve(np.array([0.0, 2.0]), np.array([2e-6, 1e-6]))
    with pytest.raises(InputError, match="equal 1-d arrays"):
        VolumeCurve(np.array([0.0, 1.0, 2.0]), np.array([1e-6, 2e-6]))


def test_refusals_and_input_errors():
    model = InflationModel(synthetic_volume_curve(), CalibrationParams(supply_pressure=TANK), 2,
                           max_pulse_ms=100, full_vent_ms=1500)
    state = PressureObserver(model).state
    with pytest.raises(RefusedError, match="above the supply pressure"):
        model.durations([60e3, 0.0], state)
    with pytest.raises(RefusedError, match="above the 100 ms cap"):
        model.durations([45e3, 0.0], state)
    with pytest.raises(InputError, match="must be >= 0"):
        model.durations([-1.0, 0.0], state)
    with pytest.raises(InputError, match=r"shape \(3,\), expected \(2,\)"):
        model.durations([1.0, 2.0, 3.0], state)
    with pytest.raises(InputError, match="2 chambers"):
        InflationModel([synthetic_volume_curve()], CalibrationParams(supply_pressure=TANK), 2, 100, 1500)
    with pytest.raises(InputError, match="process"):
        CalibrationParams(process="polytropic")
    assert model.durations([10.0, 0.0], state).tolist() == [[0, 0], [0, 0]]  # within tolerance


def test_observer_vent_and_sensor():
    model = InflationModel(synthetic_volume_curve(), CalibrationParams(supply_pressure=TANK), 2, 2000, 1500)
    obs = PressureObserver(model)
    p = obs.commanded(0, "inflate", 100)
    assert 0 < p < CalibrationParams(supply_pressure=TANK).supply_pressure
    assert obs.commanded(0, "exhaust", 1500) == 0.0
    obs.sensed(1, 12e3)
    assert obs.state.sensed.tolist() == [False, True] and obs.state.pressures[1] == 12e3
    obs.vented()
    assert obs.state.pressures.tolist() == [0.0, 0.0]


def test_tabulated_flow_time_matches_the_quadrature():
    """The model's tabulated t(p) (what durations use) agrees with flow_time's adaptive quadrature."""
    from pneu_ros.actuate.model import CalibrationParams, InflationModel, flow_time, synthetic_volume_curve

    curve, params = synthetic_volume_curve(), CalibrationParams(supply_pressure=TANK)
    model = InflationModel(curve, params, 1, max_pulse_ms=2000, full_vent_ms=1500)
    rng = np.random.default_rng(3)
    pairs = rng.uniform(250.0, 0.95 * params.supply_pressure, size=(12, 2))
    for a, b in pairs:
        assert model.cached_flow_time(0, a, b) == pytest.approx(flow_time(a, b, curve, params), abs=1e-5)
    assert model._flow_time_cache == {}  # all answered from the table


def test_tabulated_pressure_after_matches_the_ode():
    """pressure_after (the observer's step, from the table) agrees with simulate's ODE solve."""
    from pneu_ros.actuate.model import CalibrationParams, InflationModel, integrate_pressure, synthetic_volume_curve

    curve, params = synthetic_volume_curve(), CalibrationParams(supply_pressure=TANK)
    model = InflationModel(curve, params, 1, max_pulse_ms=2000, full_vent_ms=1500)
    rng = np.random.default_rng(4)
    for _ in range(10):
        p0 = float(rng.uniform(0.0, 0.9 * params.supply_pressure))
        ms = int(rng.integers(1, 1500))
        for kind in ("inflate", "exhaust"):
            want = float(integrate_pressure(p0, kind, ms / 1000.0, curve, params))
            assert model.pressure_after(0, p0, kind, ms) == pytest.approx(want, abs=1.0), (p0, kind, ms)
    assert model._pressure_cache == {}  # all answered from the table


def test_a_full_vent_too_short_to_empty_a_chamber_is_refused():
    # 100 ms is above the firmware's floor, but leaves ~18 kPa of a 50 kPa charge: the observer
    # and the firmware's budget would count such a "full vent" as empty.
    with pytest.raises(InputError, match="full_vent_ms: 100 ms of exhaust leaves chamber 0 at"):
        InflationModel(synthetic_volume_curve(), CalibrationParams(supply_pressure=TANK), 2,
                       max_pulse_ms=2000, full_vent_ms=100)
    InflationModel(synthetic_volume_curve(), CalibrationParams(supply_pressure=TANK), 2,
                   max_pulse_ms=2000, full_vent_ms=1500)
