"""Inflation-time model: from target and current gauge pressures to valve-open durations.

The paper (Sec. 6) sets pressure by inflation time because it has no sensors. This module
makes that time a model instead of a recorded number.

Plant (one chamber). A compliant chamber of volume ``V(p)`` (from the FEM design, passed as
a :class:`VolumeCurve`) plus a rigid tube dead volume ``V_d`` fills from a tank at supply
pressure ``p_s`` through the inflation valve, and empties to the atmosphere through the
exhaust valve. Each valve is an ISO 6358 orifice: with absolute upstream and downstream
pressures ``P1 > P2``, ``r = P2 / P1``,

    m_dot = C rho_0 P1 sqrt(T_0 / T) psi(r),
    psi = 1                                   if r <= b (choked)
    psi = sqrt(1 - ((r - b) / (1 - b))^2)     otherwise,

with the sonic conductance ``C`` (m^3/(s Pa)), the critical pressure ratio ``b`` and the ISO
8778 reference state ``rho_0 = 1.185 kg/m^3``, ``T_0 = 293.15 K``. The gas in the chamber
follows ``P (V + V_d)^n = const`` along the flow (``n = 1`` isothermal, ``n = 1.4``
adiabatic), so with ``P = p + P_atm``:

    dp/dt = +- n R T m_dot / (V(p) + V_d + n P V'(p)).

The time from ``p_a`` to ``p_b`` is the quadrature ``t = integral dp / |dp/dt|``; its
endpoint singularities near ``r = 1`` are of the integrable ``1/sqrt`` kind. A valve's
``valve_dead_time`` (s) is the net delay between the command and the start of flow; the
commanded duration is the flow time plus that delay, rounded to the firmware's 1 ms.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config import check_ranges
from ..errors import InputError, RefusedError

P_ATM = 101325.0  # Pa
R_AIR = 287.05  # J/(kg K)
RHO_ANR = 1.185  # kg/m^3, ISO 8778 reference atmosphere
T_ANR = 293.15  # K
GAMMA_AIR = 1.4


@dataclasses.dataclass(frozen=True)
class CalibrationParams:
    """Pneumatic calibration of one chamber's line (config/calibration.yaml, ``calibration``).

    sonic_conductance: C of the inflation path, m^3/(s Pa). exhaust_conductance: C of the
    exhaust path. critical_pressure_ratio: b, dimensionless in (0, 1). dead_volume: tube
    and fitting volume, m^3. supply_pressure: tank gauge pressure, Pa. valve_dead_time: net
    command-to-flow delay, s. temperature: supply gas temperature, K. process:
    "isothermal" or "adiabatic".
    """

    sonic_conductance: float = 2.0e-9
    exhaust_conductance: float = 2.0e-9
    critical_pressure_ratio: float = 0.4
    dead_volume: float = 2.0e-6
    supply_pressure: float = 200.0e3
    valve_dead_time: float = 0.005
    temperature: float = 293.15
    process: str = "isothermal"

    def __post_init__(self) -> None:
        check_ranges(self, "calibration",
                     positive=("sonic_conductance", "exhaust_conductance", "supply_pressure", "temperature"),
                     non_negative=("dead_volume", "valve_dead_time"))
        if not 0 < self.critical_pressure_ratio < 1:
            raise InputError("calibration.critical_pressure_ratio: must be in (0, 1), "
                             f"got {self.critical_pressure_ratio!r}")
        if self.process not in ("isothermal", "adiabatic"):
            raise InputError(f"calibration.process: {self.process!r} is not 'isothermal' or 'adiabatic'")

    @property
    def polytropic_index(self) -> float:
        return 1.0 if self.process == "isothermal" else GAMMA_AIR


@dataclasses.dataclass(frozen=True)
class VolumeCurve:
    """Chamber volume against gauge pressure: ``pressures (k,) Pa`` increasing from 0, ``volumes (k,) m^3``.

    Interpolated monotonically (PCHIP); above the last sample the last slope continues.
    """

    pressures: NDArray[np.float64]
    volumes: NDArray[np.float64]
    # The PCHIP interpolant of the samples and its derivative (scipy has no types), built by __post_init__.
    _interp: Any = dataclasses.field(init=False, repr=False, compare=False)
    _slope: Any = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        p = np.asarray(self.pressures, dtype=np.float64)
        v = np.asarray(self.volumes, dtype=np.float64)
        if p.ndim != 1 or p.shape != v.shape or len(p) < 2:
            raise InputError(f"volume curve: pressures {p.shape} and volumes {v.shape} "
                             "must be equal 1-d arrays of >= 2")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            raise InputError("volume curve: non-finite values")
        if p[0] != 0 or np.any(np.diff(p) <= 0):
            raise InputError("volume curve: pressures must start at 0 Pa and increase strictly")
        if np.any(v <= 0) or np.any(np.diff(v) < 0):
            raise InputError("volume curve: volumes must be > 0 and non-decreasing")
        object.__setattr__(self, "pressures", p)
        object.__setattr__(self, "volumes", v)
        from scipy.interpolate import PchipInterpolator

        interp = PchipInterpolator(p, v, extrapolate=False)
        object.__setattr__(self, "_interp", interp)
        object.__setattr__(self, "_slope", interp.derivative())

    @classmethod
    def from_callable(cls, volume: Callable[[NDArray[np.float64]], ArrayLike], max_pressure: float,
                      samples: int = 65) -> VolumeCurve:
        """Sample ``volume(p) -> m^3`` (vectorized over Pa) on [0, max_pressure]."""
        p = np.linspace(0.0, max_pressure, samples)
        return cls(p, np.asarray(volume(p), dtype=np.float64))

    def volume(self, p: ArrayLike) -> NDArray[np.float64]:
        """V(p), m^3, for gauge pressures p (Pa); clamps below 0."""
        p = np.maximum(np.asarray(p, dtype=np.float64), 0.0)
        top = self.pressures[-1]
        inside = np.asarray(self._interp(np.minimum(p, top)))
        return inside + np.maximum(p - top, 0.0) * self.compliance(top)

    def compliance(self, p: ArrayLike) -> NDArray[np.float64]:
        """dV/dp, m^3/Pa."""
        p = np.clip(np.asarray(p, dtype=np.float64), 0.0, self.pressures[-1])
        return np.maximum(np.asarray(self._slope(p)), 0.0)


def synthetic_volume_curve(rest_volume: float = 20e-6, inflated_volume: float = 45e-6,
                           half_pressure: float = 25e3, max_pressure: float = 150e3) -> VolumeCurve:
    """A stiffening balloon-like chamber: V = V0 + (V1 - V0) p / (p + p_half), m^3 over Pa.

    Stands in for the FEM design's curve (tens of cm^3) until the design provides one.
    """
    return VolumeCurve.from_callable(
        lambda p: rest_volume + (inflated_volume - rest_volume) * p / (p + half_pressure), max_pressure)


def iso6358_mass_flow(upstream: ArrayLike, downstream: ArrayLike, conductance: float,
                      critical_ratio: float, temperature: float) -> NDArray[np.float64]:
    """ISO 6358 mass flow (kg/s) from absolute pressures (Pa); 0 when downstream >= upstream."""
    p1 = np.asarray(upstream, dtype=np.float64)
    r = np.clip(np.asarray(downstream, dtype=np.float64) / p1, 0.0, 1.0)
    b = critical_ratio
    psi = np.where(r <= b, 1.0, np.sqrt(np.clip(1.0 - ((r - b) / (1.0 - b)) ** 2, 0.0, 1.0)))
    return conductance * RHO_ANR * p1 * np.sqrt(T_ANR / temperature) * psi


def pressure_rate(p: ArrayLike, kind: str, curve: VolumeCurve, params: CalibrationParams) -> NDArray[np.float64]:
    """dp/dt (Pa/s) of the chamber at gauge pressure p with one valve open ("inflate" | "exhaust")."""
    p = np.asarray(p, dtype=np.float64)
    absolute = p + P_ATM
    n = params.polytropic_index
    if kind == "inflate":
        mdot = iso6358_mass_flow(params.supply_pressure + P_ATM, absolute, params.sonic_conductance,
                                 params.critical_pressure_ratio, params.temperature)
    elif kind == "exhaust":
        mdot = -iso6358_mass_flow(absolute, P_ATM, params.exhaust_conductance,
                                  params.critical_pressure_ratio, params.temperature)
    else:
        raise InputError(f"valve kind {kind!r}: expected 'inflate' or 'exhaust'")
    capacity = curve.volume(p) + params.dead_volume + n * absolute * curve.compliance(p)
    return n * R_AIR * params.temperature * mdot / capacity


def flow_time(p_from: float, p_to: float, curve: VolumeCurve, params: CalibrationParams) -> float:
    """Seconds of open valve to go from p_from to p_to (Pa gauge); inflate if p_to > p_from."""
    from scipy.integrate import quad

    if p_to == p_from:
        return 0.0
    kind = "inflate" if p_to > p_from else "exhaust"
    if kind == "inflate" and p_to > params.supply_pressure:
        raise RefusedError(f"target {p_to:.0f} Pa is above the supply pressure {params.supply_pressure:.0f} Pa")
    if kind == "exhaust" and p_to < 0:
        raise RefusedError(f"target {p_to:.0f} Pa is below the atmosphere")
    lo, hi = sorted((p_from, p_to))
    value, _ = quad(lambda p: 1.0 / abs(float(pressure_rate(p, kind, curve, params))), lo, hi, limit=200,
                    epsrel=1e-7)
    return float(value)


def integrate_pressure(p0: float, kind: str, duration_s: float, curve: VolumeCurve, params: CalibrationParams,
                       t_eval: NDArray[np.float64] | None = None, dead_time: bool = True) -> NDArray[np.float64]:
    """Pressure (Pa) after a command holding one valve open for ``duration_s`` s.

    With ``t_eval`` (s from the command) returns p at those times (the valve stays open past
    ``duration_s`` only if t_eval says so: it closes at duration_s); otherwise the final p.
    Flow starts ``valve_dead_time`` after the command when ``dead_time``.
    """
    from scipy.integrate import solve_ivp

    delay = params.valve_dead_time if dead_time else 0.0
    t_open, t_close = delay, max(duration_s, delay)

    def rhs(_t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.atleast_1d(pressure_rate(y[0], kind, curve, params))

    if t_eval is None:
        if t_close <= t_open:
            return np.asarray(p0)
        sol = solve_ivp(rhs, (t_open, t_close), [p0], rtol=1e-8, atol=1e-3, method="LSODA")
        return np.asarray(_clamp(sol.y[0, -1], kind, params))
    t_eval = np.asarray(t_eval, dtype=np.float64)
    out = np.full(t_eval.shape, float(p0))
    if t_close > t_open:
        sol = solve_ivp(rhs, (t_open, t_close), [p0], rtol=1e-8, atol=1e-3, method="LSODA", dense_output=True)
        during = (t_eval > t_open) & (t_eval <= t_close)
        out[during] = sol.sol(t_eval[during])[0]
        out[t_eval > t_close] = sol.y[0, -1]
    return _clamp(out, kind, params)


def inflation_response(times: ArrayLike, curve: VolumeCurve, params: CalibrationParams, p0: float = 0.0,
                       samples: int = 800) -> NDArray[np.float64]:
    """p(t) (Pa) of an inflation from p0 with the valve held open, at ``times`` (s from the command).

    Inverts the quadrature t(p) on a grid instead of integrating in time: smooth in the
    parameters (what a least-squares fit needs) and vectorized. With p = p_s - w^2 the
    1/sqrt singularity at the supply pressure becomes a regular integrand in w.
    """
    times = np.asarray(times, dtype=np.float64)
    ps = params.supply_pressure
    if not 0 <= p0 < ps:
        raise InputError(f"inflation response: p0 = {p0!r} Pa must be in [0, supply {ps!r})")
    w = np.linspace(np.sqrt(ps - p0), 1e-4 * np.sqrt(ps), samples)
    p = ps - w ** 2
    dt_dw = 2.0 * w / pressure_rate(p, "inflate", curve, params)  # dt = -dp / f, dp = -2 w dw
    t = np.concatenate([[0.0], np.cumsum(0.5 * (dt_dw[1:] + dt_dw[:-1]) * -np.diff(w))])
    flow_t = times - params.valve_dead_time
    return np.where(flow_t <= 0, p0, np.interp(flow_t, t, p))


def _clamp(p: ArrayLike, kind: str, params: CalibrationParams) -> NDArray[np.float64]:
    # The ODE's equilibria are the supply pressure and 0; the integrator may overshoot them by
    # its tolerance, which is not physical.
    return np.clip(np.asarray(p, dtype=np.float64), 0.0, params.supply_pressure)


@dataclasses.dataclass(frozen=True)
class ObserverState:
    """Per-chamber pressure estimate: ``pressures (c,) Pa``, ``sensed (c,) bool`` (from a sensor)."""

    pressures: NDArray[np.float64]
    sensed: NDArray[np.bool_]


_Item = TypeVar("_Item")


class InflationModel:
    """Durations for target pressures, per chamber.

    ``curves`` and ``params`` are one per chamber (or one shared by all). ``tolerance_pa``:
    targets closer than that to the estimate need no pulse. ``vent_below_pa``: a target at or
    below it is reached by a full vent of ``full_vent_ms`` (which also re-zeroes the
    observer and the firmware's inflate budget).
    """

    def __init__(self, curves: VolumeCurve | Sequence[VolumeCurve],
                 params: CalibrationParams | Sequence[CalibrationParams],
                 n_chambers: int, max_pulse_ms: int, full_vent_ms: int, tolerance_pa: float = 50.0,
                 vent_below_pa: float = 200.0) -> None:
        self.n_chambers = n_chambers
        self.curves = self._per_chamber(curves, VolumeCurve, "curves")
        self.params = self._per_chamber(params, CalibrationParams, "params")
        self.max_pulse_ms = max_pulse_ms
        self.full_vent_ms = full_vent_ms
        self.tolerance_pa = tolerance_pa
        self.vent_below_pa = vent_below_pa
        # A pose sequence revisits the same few (from, to) pairs; the quadrature and the
        # ODE solve behind them take milliseconds, a lookup microseconds. Keys are rounded to
        # CACHE_RESOLUTION_PA, far below what a ms of valve time changes (~100 Pa).
        self._flow_time_cache: dict[tuple[int, float, float], float] = {}
        self._pressure_cache: dict[tuple[int, str, float, float], float] = {}
        self._tables: dict[int, tuple[NDArray[np.float64], ...]] = {}
        for c in range(n_chambers):
            # A full vent re-zeroes the estimate (and the firmware's inflate budget): it must empty
            # the chamber from the most it can hold, or the estimate would drift low pulse by pulse.
            supply = self.params[c].supply_pressure
            left = self.pressure_after(c, supply, "exhaust", full_vent_ms)
            if left > vent_below_pa:
                raise InputError(f"full_vent_ms: {full_vent_ms} ms of exhaust leaves chamber {c} at {left:.0f} Pa "
                                 f"from the {supply:.0f} Pa supply, above vent_below_pa {vent_below_pa:.0f} Pa; "
                                 f"raise full_vent_ms in the hardware file")

    CACHE_RESOLUTION_PA = 0.1
    CACHE_SIZE = 4096

    def _key(self, p: float) -> float:
        return round(p / self.CACHE_RESOLUTION_PA) * self.CACHE_RESOLUTION_PA

    TABLE_SAMPLES = 8001

    def _time_tables(self, chamber: int) -> tuple[NDArray[np.float64], ...]:
        """Cumulative open-valve time on a pressure grid, built once per chamber (vectorized).

        Returns ``(p_in, t_in, p_ex, t_ex)``: ``t_in(p)`` s to inflate from 0 to p, increasing
        on ``p_in`` up to just below the supply; ``t_ex(p)`` s to exhaust from p down to the
        grid's bottom, increasing on ``p_ex``. The substitutions p = p_s - w^2 (inflate) and
        p = u^2 (exhaust) make the 1/sqrt singularities at the supply and at 0 Pa regular, so
        the trapezoid rule matches :func:`flow_time`'s adaptive quadrature to microseconds.
        """
        if chamber not in self._tables:
            curve, params, n = self.curves[chamber], self.params[chamber], self.TABLE_SAMPLES
            ps = params.supply_pressure
            w = np.linspace(np.sqrt(ps), 1e-4 * np.sqrt(ps), n)
            p_in = ps - w ** 2
            dt_dw = 2.0 * w / pressure_rate(p_in, "inflate", curve, params)
            t_in = np.concatenate([[0.0], np.cumsum(0.5 * (dt_dw[1:] + dt_dw[:-1]) * -np.diff(w))])
            u = np.linspace(1e-4 * np.sqrt(ps), np.sqrt(ps), n)
            p_ex = u ** 2
            dt_du = 2.0 * u / np.abs(pressure_rate(p_ex, "exhaust", curve, params))
            t_ex = np.concatenate([[0.0], np.cumsum(0.5 * (dt_du[1:] + dt_du[:-1]) * np.diff(u))])
            self._tables[chamber] = (p_in, t_in, p_ex, t_ex)
        return self._tables[chamber]

    def cached_flow_time(self, chamber: int, p_from: float, p_to: float) -> float:
        """:func:`flow_time` for one chamber: from tabulated cumulative times where both ends lie
        inside the table, by quadrature (memoized) otherwise. The observer's estimates vary
        continuously once pulses are cut short, so a memo alone would miss on almost every call,
        and one quadrature takes ~0.1 s."""
        if p_to != p_from:
            p_in, t_in, p_ex, t_ex = self._time_tables(chamber)
            if p_to > p_from and p_in[0] <= p_from and p_to <= p_in[-1]:
                return float(np.interp(p_to, p_in, t_in) - np.interp(p_from, p_in, t_in))
            if p_to < p_from and p_ex[0] <= p_to and p_from <= p_ex[-1]:
                return float(np.interp(p_from, p_ex, t_ex) - np.interp(p_to, p_ex, t_ex))
        key = (chamber, self._key(p_from), self._key(p_to))
        if key not in self._flow_time_cache:
            if len(self._flow_time_cache) >= self.CACHE_SIZE:
                self._flow_time_cache.clear()
            self._flow_time_cache[key] = flow_time(key[1], key[2], self.curves[chamber], self.params[chamber])
        return self._flow_time_cache[key]

    def pressure_after(self, chamber: int, p0: float, kind: str, ms: float) -> float:
        """:func:`simulate`'s final pressure for one chamber and one pulse of ``ms`` ms (may be fractional).

        Inverts the tabulated open-valve time t(p) (see :meth:`_time_tables`; ~µs), which is
        what the same ODE integrates to; outside the table, :func:`simulate` (memoized, ~ms)."""
        params = self.params[chamber]
        flow_s = max(0.0, ms / 1000.0 - params.valve_dead_time)
        if kind in ("inflate", "exhaust") and flow_s == 0.0:
            return float(p0)
        p_in, t_in, p_ex, t_ex = self._time_tables(chamber)
        if kind == "inflate" and p_in[0] <= p0 <= p_in[-1]:
            return float(np.interp(np.interp(p0, p_in, t_in) + flow_s, t_in, p_in))
        if kind == "exhaust" and p_ex[0] <= p0 <= p_ex[-1]:
            t = np.interp(p0, p_ex, t_ex) - flow_s
            return 0.0 if t <= 0.0 else float(np.interp(t, t_ex, p_ex))
        key = (chamber, kind, ms, self._key(p0))
        if key not in self._pressure_cache:
            if len(self._pressure_cache) >= self.CACHE_SIZE:
                self._pressure_cache.clear()
            self._pressure_cache[key] = float(integrate_pressure(key[3], kind, ms / 1000.0, self.curves[chamber],
                                                       self.params[chamber]))
        return self._pressure_cache[key]

    def _per_chamber(self, value: _Item | Sequence[_Item], cls: type[_Item], name: str) -> list[_Item]:
        if isinstance(value, cls):
            return [value] * self.n_chambers
        # Not one cls, so a sequence of them (mypy does not narrow a type variable on a failed isinstance).
        items = list(cast("Sequence[_Item]", value))
        if len(items) != self.n_chambers:
            raise InputError(f"inflation model: {len(items)} {name} for {self.n_chambers} chambers")
        return items

    def command_ms(self, chamber: int, p_from: float, p_to: float) -> tuple[int, int]:
        """(inflate_ms, exhaust_ms) for one chamber; at most one is nonzero."""
        params = self.params[chamber]
        if not np.isfinite(p_to) or p_to < 0:
            raise InputError(f"target pressure of chamber {chamber}: {p_to!r} Pa must be >= 0")
        if p_to <= self.vent_below_pa:
            return (0, self.full_vent_ms) if p_from > self.vent_below_pa else (0, 0)
        if abs(p_to - p_from) <= self.tolerance_pa:
            return (0, 0)
        seconds = self.cached_flow_time(chamber, p_from, p_to) + params.valve_dead_time
        ms = int(round(seconds * 1000.0))
        if ms > self.max_pulse_ms:
            raise RefusedError(f"chamber {chamber}: {p_from:.0f} -> {p_to:.0f} Pa needs a {ms} ms pulse, "
                               f"above the {self.max_pulse_ms} ms cap")
        return (ms, 0) if p_to > p_from else (0, ms)

    def durations(self, target_pressures: ArrayLike, observer_state: ObserverState) -> NDArray[np.int64]:
        """``(c, 2) int64`` ms: column 0 inflate, column 1 exhaust, for targets ``(c,)`` Pa gauge."""
        targets = np.asarray(target_pressures, dtype=np.float64)
        if targets.shape != (self.n_chambers,):
            raise InputError(f"target pressures: shape {targets.shape}, expected ({self.n_chambers},)")
        return np.array([self.command_ms(i, float(observer_state.pressures[i]), float(targets[i]))
                         for i in range(self.n_chambers)], dtype=np.int64).reshape(self.n_chambers, 2)


class PressureObserver:
    """Open-loop pressure estimate per chamber, advanced by the commands sent to the valves.

    A full vent (exhaust open at least ``full_vent_ms``) re-zeroes a chamber exactly; a
    sensor reading, when there is one, replaces the estimate.
    """

    def __init__(self, model: InflationModel) -> None:
        self.model = model
        n = model.n_chambers
        self._p = np.zeros(n)
        self._sensed = np.zeros(n, dtype=bool)

    @property
    def state(self) -> ObserverState:
        return ObserverState(self._p.copy(), self._sensed.copy())

    def commanded(self, chamber: int, kind: str, ms: int) -> float:
        """Account for a pulse the device accepted; returns the new estimate (Pa)."""
        if kind == "hold" or ms <= 0:
            return float(self._p[chamber])
        if kind == "exhaust" and ms >= self.model.full_vent_ms:
            self._p[chamber] = 0.0
        else:
            self._p[chamber] = self.model.pressure_after(chamber, float(self._p[chamber]), kind, ms)
        self._sensed[chamber] = False
        return float(self._p[chamber])

    def vented(self, chamber: int | None = None) -> None:
        """A full vent of one chamber or (None) all of them: the pressure is 0 again."""
        if chamber is None:
            self._p[:] = 0.0
            self._sensed[:] = False
        else:
            self._p[chamber] = 0.0
            self._sensed[chamber] = False

    def assume(self, chamber: int, pressure: float) -> None:
        """Set one chamber's open-loop estimate (Pa), e.g. after a pulse that was cut short."""
        self._p[chamber] = max(0.0, float(pressure))
        self._sensed[chamber] = False

    def sensed(self, chamber: int, pressure: float) -> None:
        self._p[chamber] = pressure
        self._sensed[chamber] = True
