"""The palette in the loop: from the continuous optimum to a design made of printable materials.

The optimizer (Sec. 5.2) gives every frame group a continuous Young's modulus; the printer
makes ten, and the paper takes the nearest. Here two schedules snap the groups onto the palette
and the one with the smaller largest Hausdorff distance is kept: all groups at once, then the
pressures re-optimized; or ``optimize.palette_rounds`` rounds, each fixing the free groups
nearest (in log E) to an entry, so that a fraction k/rounds is fixed after round k, with
Levenberg–Marquardt re-optimizing what is still free for at most ``optimize.palette_iterations``
iterations. Tets outside every group take the palette's base materials. The result is exactly
what is printed: fabrication's quantization is then the identity.

docs/printable.md compares the schedules with nearest-entry snapping, on the coarse bend and
the test scene.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ConvergenceError, InputError
from ..fem.params import FemParams
from .materials import MaterialMap, logit
from .optimizer import DesignResult, optimize_problem
from .palette import Palette
from .params import OptimizeParams
from .problem import DesignProblem, PneumaticObjective


@dataclasses.dataclass(frozen=True, eq=False)
class PaletteDesign:
    """The design on the palette and how it was reached.

    Attributes:
        result: the design on the original problem's groups: ``group_modulus`` and
            ``tet_modulus`` are palette moduli, ``tet_poisson`` the palette's ν,
            ``pressures`` re-optimized.
        group_material: ``(G,)`` palette index per group.
        continuous: the continuous optimum it started from.
        rounds: per round, a dict (snapped groups, iterations, Hausdorff, seconds).
        seconds: wall time of the palette stage, s.
    """

    result: DesignResult
    group_material: NDArray[np.int64]
    continuous: DesignResult
    rounds: tuple[dict[str, Any], ...]
    seconds: float

    def tet_material(self, materials: MaterialMap, palette: Palette) -> NDArray[np.int64]:
        """``(m,)`` the palette index of every tet of the design (``materials``: the problem's map)."""
        entry = palette.nearest(materials.base_modulus)
        inside = materials.group >= 0
        entry[inside] = self.group_material[materials.group[inside]]
        return entry

    def to_json(self, palette: Palette) -> dict[str, Any]:
        return {"rounds": list(self.rounds), "seconds": self.seconds,
                "group_material": [palette.materials[k].name for k in self.group_material],
                "continuous_hausdorff": list(self.continuous.hausdorff),
                "continuous_pressures": self.continuous.pressures.tolist(),
                "continuous_youngs_modulus": self.continuous.group_modulus.tolist(),
                "hausdorff": list(self.result.hausdorff)}


def _snapped_materials(materials: MaterialMap, palette: Palette, base_entry: NDArray[np.int64],
                       group_entry: NDArray[np.int64]) -> tuple[MaterialMap, NDArray[np.int64]]:
    """The material map with the groups whose ``group_entry >= 0`` fixed at that palette entry;
    returns it and the original index of each group still free."""
    moduli, ratios = palette.youngs_moduli, palette.poisson_ratios
    entry = base_entry.copy()
    inside = materials.group >= 0
    entry[inside] = group_entry[materials.group[inside]]
    free_groups = np.flatnonzero(group_entry < 0)
    renumber = np.full(materials.n_groups, -1, dtype=np.int64)
    renumber[free_groups] = np.arange(len(free_groups))
    group = np.where(inside, renumber[np.maximum(materials.group, 0)], -1)
    fixed = group < 0
    base_modulus = np.where(fixed, moduli[np.maximum(entry, 0)], materials.base_modulus)
    base_poisson = np.where(fixed, ratios[np.maximum(entry, 0)], 0.0)
    return dataclasses.replace(materials, base_modulus=base_modulus, group=group, n_groups=len(free_groups),
                               base_poisson=base_poisson), free_groups


def _state_of(objective: Any, logits: NDArray[np.float64], result: DesignResult) -> Any:
    """The objective's state at ``logits`` and ``result``'s pressures and rigid motions."""
    rotations = np.stack([m[:3, :3] for m in result.rigid_motions])
    translations = np.stack([(m[:3, 3] - objective.centre + m[:3, :3] @ objective.centre) / objective.length
                             for m in result.rigid_motions])
    return objective.solve_state(logits, result.pressures / objective.pressure_scale, rotations, translations,
                                 list(result.equilibrium_positions))


def _round_by_model(objective: Any, state: Any, snap: NDArray[np.int64], candidates: NDArray[np.float64]
                    ) -> NDArray[np.int64]:
    """Choose, for each group ``snap`` (the objective's numbering), one of its two candidate logits
    ``candidates (len(snap), 2)`` (the palette entries just below and above it).

    The choice minimizes the Gauss–Newton model of the objective with every other unknown (the
    free groups, the pressures, the rigid motions) re-optimized: for steps δ_S of the snapped
    logits the model is 2cᵀδ_S + δ_SᵀQδ_S with the Schur complement Q = H_SS - H_SF H_FF⁻¹ H_FS
    and c = g_S - H_SF H_FF⁻¹ g_F. Greedy flips from the nearer candidate, until none helps.
    Returns the chosen column (0 or 1) per group.
    """
    linearization, _ = objective.linearize(state)
    h, g = linearization.hessian, linearization.gradient
    rest = np.setdiff1d(np.arange(len(g)), snap)
    h_ff = h[np.ix_(rest, rest)]
    h_ff = h_ff + 1e-12 * max(float(np.max(np.diag(h_ff), initial=0.0)), 1e-300) * np.eye(len(rest))
    h_fs = h[np.ix_(rest, snap)]
    solved = np.linalg.solve(h_ff, np.column_stack([h_fs, g[rest]])) if len(rest) else np.zeros((0, len(snap) + 1))
    q = h[np.ix_(snap, snap)] - h_fs.T @ solved[:, :-1]
    c = g[snap] - h_fs.T @ solved[:, -1]
    t = state.logits[snap]
    steps = candidates - t[:, None]
    choice = np.argmin(np.abs(steps), axis=1)
    delta = steps[np.arange(len(snap)), choice]
    q_delta = q @ delta
    for _ in range(20):
        changed = False
        for i in range(len(snap)):
            other = 1 - choice[i]
            change = steps[i, other] - delta[i]
            if change == 0:
                continue
            gain = 2 * c[i] * change + 2 * change * q_delta[i] + q[i, i] * change**2
            if gain < 0:
                choice[i], delta[i] = other, steps[i, other]
                q_delta += q[:, i] * change
                changed = True
        if not changed:
            break
    return choice


def nearest_entry_design(problem: DesignProblem, continuous: DesignResult, palette: Palette,
                         params: OptimizeParams = OptimizeParams(), fem_params: FemParams = FemParams()
                         ) -> DesignResult:
    """The paper's way, for comparison: every group at its nearest palette entry (log E) and the
    bases at the palette's base materials, at the continuous optimum's pressures (no re-optimization)."""
    from .optimizer import _result

    materials = problem.materials
    base_entry = np.where(materials.group < 0, palette.nearest(materials.base_modulus), -1).astype(np.int64)
    group_entry = palette.nearest(continuous.group_modulus) if materials.n_groups else np.zeros(0, dtype=np.int64)
    snapped, _ = _snapped_materials(materials, palette, base_entry, group_entry)
    objective = PneumaticObjective(dataclasses.replace(problem, materials=snapped), params, fem_params)
    start = time.perf_counter()
    state = objective.solve_state(np.zeros(0), continuous.pressures / objective.pressure_scale,
                                  np.tile(np.eye(3), (objective.n_targets, 1, 1)), np.zeros((objective.n_targets, 3)),
                                  list(continuous.equilibrium_positions))
    if state is None:
        raise InputError("nearest-entry design: an equilibrium did not converge")
    return _result(objective, state, objective.objective(state), 0, "nearest entry", [], time.perf_counter() - start,
                   0, objective.hausdorff(state))


def _continued_positions(problem: DesignProblem, before: DesignResult, after: DesignProblem,
                         logits: NDArray[np.float64], params: OptimizeParams, fem_params: FemParams,
                         steps: int = 4) -> list[NDArray[np.float64]] | None:
    """Warm starts of ``after``'s equilibria at ``before``'s pressures: the moduli move from
    ``before``'s to ``after``'s (at ``logits``) in ``steps`` steps in log E, each equilibrium
    starting from the last (a jump of a group from 0.2 to 2.5 GPa at 700 kPa may be too far
    for Newton in one go). None if a step fails."""
    objective = PneumaticObjective(after, params, fem_params)
    old_e, old_nu = before.tet_modulus, before.tet_poisson
    if old_nu is None:
        old_nu = problem.materials.poisson_of(old_e)
    new_e, new_nu = after.materials.tet_modulus(logits), after.materials.tet_poisson(logits)
    positions: list[NDArray[np.float64]] = list(before.equilibrium_positions)
    for step in range(1, steps + 1):
        s = step / steps
        model = objective.model.with_material(np.exp((1 - s) * np.log(old_e) + s * np.log(new_e)),
                                              (1 - s) * old_nu + s * new_nu)
        for j, pressures in enumerate(before.pressures):
            solved = objective._solve_one(model, pressures, positions[j], fem_params)
            if solved is None:
                return None
            positions[j] = solved.x
    return positions


def _brackets(palette: Palette, modulus: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The palette entries just below and just above each modulus (the same one at the ends)."""
    moduli = palette.youngs_moduli
    upper = np.clip(np.searchsorted(moduli, modulus), 0, len(moduli) - 1)
    lower = np.clip(upper - 1, 0, len(moduli) - 1)
    exact = moduli[upper] == modulus
    lower[exact] = upper[exact]
    return lower.astype(np.int64), upper.astype(np.int64)


def _bounded_logits(beta: NDArray[np.float64], bound: float) -> NDArray[np.float64]:
    """The logits t of β in [0, 1], within ±bound (β at 0 or 1 maps to the bound)."""
    return np.clip(logit(np.clip(beta, 1e-300, 1 - 1e-16)), -bound, bound)


def _entry_logit(palette: Palette, entry: NDArray[np.int64], materials: MaterialMap,
                 bound: float) -> NDArray[np.float64]:
    """The logit t of each palette entry's modulus under the interpolation law, within ±bound."""
    return _bounded_logits(materials.beta_of(palette.youngs_moduli[entry]), bound)


def _snap_schedule(problem: DesignProblem, continuous: DesignResult, palette: Palette, params: OptimizeParams,
                   fem_params: FemParams, quiet: bool, callback: Any, say: Any, n_rounds: int
                   ) -> tuple[DesignResult, NDArray[np.int64], list[dict[str, Any]]]:
    """One snapping schedule of ``n_rounds`` rounds: ``(result, group entry (G,), per-round log)``."""
    materials = problem.materials
    n_groups = materials.n_groups
    bound = params.logit_bound
    logits = _bounded_logits(continuous.beta, bound) if n_groups else np.zeros(0)
    pressures = continuous.pressures.copy()
    base_entry = np.where(materials.group < 0, palette.nearest(materials.base_modulus), -1).astype(np.int64)
    group_entry = np.full(n_groups, -1, dtype=np.int64)
    rounds: list[dict[str, Any]] = []
    round_params = dataclasses.replace(params, max_iterations=params.palette_iterations)
    result = continuous
    for k in range(1, n_rounds + 1):
        modulus = materials.group_modulus(logits)
        nearest = palette.nearest(modulus) if n_groups else np.zeros(0, dtype=np.int64)
        distance = np.abs(np.log(modulus) - np.log(palette.youngs_moduli[nearest])) if n_groups else np.zeros(0)
        free = np.flatnonzero(group_entry < 0)
        wanted = math.ceil(k * n_groups / n_rounds) - (n_groups - len(free))
        chosen = free[np.argsort(distance[free], kind="stable")[:max(wanted, 0)]]
        group_entry[chosen] = nearest[chosen]
        if params.palette_rounding == "model" and len(chosen):
            # Below or above: the entry the Gauss-Newton model prefers once the rest adapts.
            lower, upper = _brackets(palette, modulus[chosen])
            before, _ = _snapped_materials(materials, palette, base_entry, np.where(
                np.isin(np.arange(n_groups), chosen), -1, group_entry))
            objective = PneumaticObjective(dataclasses.replace(problem, materials=before), params, fem_params)
            state = _state_of(objective, logits[free], result)
            if state is not None:
                position = np.searchsorted(free, chosen)
                candidates = np.column_stack([_entry_logit(palette, lower, materials, bound),
                                              _entry_logit(palette, upper, materials, bound)])
                pick = _round_by_model(objective, state, position, candidates)
                group_entry[chosen] = np.where(pick == 0, lower, upper)
        snapped, free_groups = _snapped_materials(materials, palette, base_entry, group_entry)
        sub_problem = dataclasses.replace(problem, materials=snapped)

        def on_iteration(entry: dict[str, Any], round_index: int = k) -> None:
            if callback is not None:
                callback({**entry, "palette_round": round_index})

        # One step first; when Newton does not follow the change in one go, four.
        guesses = (_continued_positions(problem, result, sub_problem, logits[free_groups], params, fem_params, 1)
                   or _continued_positions(problem, result, sub_problem, logits[free_groups], params, fem_params))
        if guesses is None and params.palette_rounding == "model" and len(chosen):
            # The model's choice may be a change the equilibria do not follow: take the nearest.
            group_entry[chosen] = nearest[chosen]
            snapped, free_groups = _snapped_materials(materials, palette, base_entry, group_entry)
            sub_problem = dataclasses.replace(problem, materials=snapped)
            guesses = _continued_positions(problem, result, sub_problem, logits[free_groups], params, fem_params)
        if guesses is None:
            raise ConvergenceError(f"palette round {k}: the equilibria do not follow the change to the palette "
                                   "materials, even in steps")
        result = optimize_problem(sub_problem, round_params, fem_params, quiet=quiet,
                                  initial_logits=logits[free_groups], initial_pressures=pressures,
                                  callback=on_iteration, initial_positions=guesses)
        if len(free_groups):
            logits[free_groups] = _bounded_logits(result.beta, bound)
        pressures = result.pressures
        rounds.append({"schedule": n_rounds, "round": k, "snapped_groups": int(n_groups - len(free_groups)),
                       "free_groups": len(free_groups),
                       "iterations": result.iterations, "stop_reason": result.stop_reason,
                       "hausdorff": list(result.hausdorff), "seconds": result.seconds,
                       "cpu_seconds": result.cpu_seconds})
        say(f"palette round {k}/{n_rounds}: {n_groups - len(free_groups)}/{n_groups} groups on the palette, "
            f"{result.iterations} iteration(s), Hausdorff {', '.join(f'{h:.2e}' for h in result.hausdorff)}")
    return result, group_entry, rounds


def optimize_on_palette(problem: DesignProblem, continuous: DesignResult, palette: Palette,
                        params: OptimizeParams = OptimizeParams(), fem_params: FemParams = FemParams(),
                        quiet: bool = False, callback: Any = None, log: Any = None) -> PaletteDesign:
    """Snap the frame groups of ``continuous`` onto ``palette`` progressively (see the module docstring).

    Args:
        problem: the problem ``continuous`` was optimized on.
        continuous: its continuous optimum.
        palette: the printer's materials.
        params: ``palette_rounds`` and ``palette_iterations`` set the schedule; the rest as for
            :func:`pneu_ros.optimize.optimize_problem`.
        callback: gets each iteration's log entry, with ``"palette_round"`` added.
        log: a callable taking one line per round, or None.
    """
    start = time.perf_counter()
    say = log or (lambda line: None)
    materials = problem.materials
    n_groups = materials.n_groups
    # Snapping everything at once (then the pressures adapt) and the progressive schedule each
    # win on some scenes (docs/printable.md): run both and keep the better, by the largest
    # Hausdorff distance over the targets.
    schedules = [1] + ([params.palette_rounds] if params.palette_rounds > 1 and n_groups else [])
    tried = []
    for n_rounds in schedules:
        try:
            tried.append(_snap_schedule(problem, continuous, palette, params, fem_params, quiet, callback, say,
                                        n_rounds))
        except ConvergenceError as exc:
            if n_rounds == schedules[-1] and not tried:
                raise
            say(f"palette: the {n_rounds}-round schedule stopped ({exc})")
    result, group_entry, rounds = min(tried, key=lambda t: max(t[0].hausdorff))
    rounds = [dict(r, kept=r in rounds) for t in tried for r in t[2]]
    if len(tried) > 1:
        say(f"palette: kept the {max(r['round'] for r in rounds if r['kept'])}-round schedule")
    group_modulus = palette.youngs_moduli[group_entry] if n_groups else np.zeros(0)
    beta = materials.beta_of(group_modulus)
    seconds = time.perf_counter() - start
    # The design's time and iterations are the whole optimization's: continuous and palette.
    final = dataclasses.replace(result, beta=beta, group_modulus=group_modulus,
                                n_unknowns=continuous.n_unknowns, log=continuous.log,
                                iterations=continuous.iterations + sum(r["iterations"] for r in rounds if r["kept"]),
                                stop_reason=continuous.stop_reason, seconds=continuous.seconds + seconds,
                                cpu_seconds=continuous.cpu_seconds + sum(r.get("cpu_seconds", 0.0) for r in rounds))
    return PaletteDesign(result=final, group_material=group_entry, continuous=continuous,
                         rounds=tuple(rounds), seconds=seconds)

