r"""Levenberg–Marquardt over materials and pressures (paper Sec. 5.2) and the design entry point.

Each iteration: take every target's factorized equilibrium Hessian (the equilibrium solve's
last Newton factorization, or one new factorization), solve all right-hand sides in one block
(:meth:`PneumaticObjective.linearize`), and solve the damped Gauss–Newton system
:math:`(J^TJ + \lambda D)\,\delta = -J^Tr` with Marquardt's scaling
:math:`D = \max(\operatorname{diag}(J^TJ), \epsilon \max\operatorname{diag}(J^TJ))`
(``damping_floor`` ε). Unknowns are scaled to O(1): logits t for β and p / E_soft for
pressures. Bounds (|t| <= logit_bound, 0 <= p <= max_pressure) are kept by an active set and
a projection, and the step limits (``max_logit_step``, ``max_pressure_step``) by raising λ (see
:class:`_StepSolver`). The equilibria at θ+δ are re-solved from the linear prediction
:math:`x + (\partial x/\partial\theta)\,\delta` (a warm start). A step is accepted only if it
lowers the objective; otherwise λ grows and the step is recomputed from the same
factorizations (and the same eigendecomposition). λ follows Nielsen's gain-ratio rule. The
run stops when an accepted step's relative decrease is below ``relative_decrease_tolerance``
(unless a step limit shortened it), when ``||J^T r||_inf`` is below ``gradient_tolerance``,
at ``max_iterations``, or after ``max_rejections`` rejected steps in a row.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..fem.params import FemParams
from .materials import MaterialMap, kmeans_groups, sigmoid
from .params import OptimizeParams
from .problem import DesignProblem, PneumaticObjective, State

if TYPE_CHECKING:
    from tqdm import tqdm  # imported when a run starts; untyped, so Any to mypy

    from .strength import StretchLimit

KIND_SOFT, KIND_RIGID, KIND_FRAME = 0, 1, 2


@dataclasses.dataclass(frozen=True, eq=False)
class DesignResult:
    """The optimized design.

    Attributes:
        beta: ``(G,)`` β per material group.
        group_modulus: ``(G,)`` E per group, Pa.
        tet_modulus: ``(m,)`` E per tet, Pa.
        tet_poisson: ``(m,)`` ν per tet.
        pressures: ``(K, C)`` gauge pressure per target and chamber, Pa.
        equilibrium_positions: K arrays ``(n, 3)`` m, the simulated tet mesh per target (on
            its support; ``outer_positions`` adds the rigid placement of a floating body).
        outer_positions: K arrays ``(n_outer, 3)`` m, the simulated outer surface per target.
        rigid_motions: K ``(4, 4)`` transforms applied to the simulated shape (identity when
            anchored).
        hausdorff: per target, Hausdorff distance / target bbox diagonal.
        objective, match_term, energy_term: final Φ and its parts (dimensionless); strength_term
            the strength penalty's part (0 when no tet is stretched beyond its limit).
        iterations: accepted LM iterations.
        stop_reason: why the iteration stopped.
        log: one dict per iteration (objective, hausdorff, step, damping, ...).
        seconds: optimization wall time, s.
        cpu_seconds: CPU time of this process and its target workers during the optimization, s
            (all their threads; on a shared, loaded machine a fairer measure of the work than the
            wall time).
        indefinite_factorizations: equilibria whose Hessian needed the LU fallback.
        n_unknowns: size of θ.
    """

    beta: NDArray[np.float64]
    group_modulus: NDArray[np.float64]
    tet_modulus: NDArray[np.float64]
    pressures: NDArray[np.float64]
    equilibrium_positions: tuple[NDArray[np.float64], ...]
    outer_positions: tuple[NDArray[np.float64], ...]
    rigid_motions: tuple[NDArray[np.float64], ...]
    hausdorff: tuple[float, ...]
    objective: float
    match_term: float
    energy_term: float
    iterations: int
    stop_reason: str
    log: tuple[dict[str, Any], ...]
    seconds: float
    indefinite_factorizations: int
    n_unknowns: int
    cpu_seconds: float = float("nan")
    tet_poisson: NDArray[np.float64] | None = None
    strength_term: float = 0.0


def _progress(total: int, quiet: bool) -> tqdm:
    from tqdm import tqdm

    return tqdm(total=total, desc="optimize", unit="it", file=sys.stderr,
                disable=quiet or not sys.stderr.isatty(), leave=False)


def optimize_problem(problem: DesignProblem, params: OptimizeParams = OptimizeParams(),
                     fem_params: FemParams = FemParams(), quiet: bool = False,
                     initial_logits: NDArray[np.float64] | None = None,
                     initial_pressures: NDArray[np.float64] | None = None,
                     backend: str | None = None, callback: Any = None,
                     initial_positions: Any = None) -> DesignResult:
    """Minimize the objective of :mod:`pneu_ros.optimize.problem` by Levenberg–Marquardt.

    Args:
        problem: mesh, chambers, targets, anchors and material groups.
        params: optimization settings.
        fem_params: equilibrium solver settings.
        quiet: no progress bar.
        initial_logits: ``(G,)`` start t (default: logit(initial_beta)).
        initial_pressures: ``(K, C)`` Pa start (default 0).
        callback: called with each iteration's log entry (a dict), for example to print it.
        initial_positions: per target ``(n, 3)`` m, warm starts of the first equilibria (for a
            start at large pressures, such as a continuation from an earlier design).
    """
    start = time.perf_counter()
    cpu_start = time.process_time()
    objective = PneumaticObjective(problem, params, fem_params, backend)
    worker_cpu_start = objective.worker_cpu_seconds()
    state = objective.initial_state(initial_logits, initial_pressures, initial_positions)
    value = objective.objective(state)
    log: list[dict[str, Any]] = [_log_entry(objective, state, 0, value, 0.0, float("nan"), 0, start)]
    damping = params.initial_damping
    growth = 2.0
    iterations = 0
    indefinite = 0
    stop_reason = "iteration limit"
    with _progress(params.max_iterations, quiet) as bar:
        while iterations < params.max_iterations:
            probe = _linearization_point(objective, state, params)
            # Linearize at the probe if there is one; if none of its steps lowers the
            # objective, at the iterate itself.
            bases = ([] if probe is None else [probe]) + [(state, value)]
            accepted = None
            # The best trial from the probe that lowers the probe's own objective (see below).
            off_rest: tuple[Any, float, Any, bool, float, float] | None = None
            rejections = 0
            start_damping = damping
            gradient_small = False
            for base, base_value in bases:
                damping = start_damping
                linearization, _ = objective.linearize(base)
                indefinite += linearization.indefinite
                g = linearization.gradient
                h = linearization.hessian
                if float(np.max(np.abs(g), initial=0.0)) < params.gradient_tolerance:
                    gradient_small = True
                    continue
                diagonal = np.diag(h).copy()
                # Marquardt's scaling with a floor: a saturated β (or, at rest, every β: the
                # shape does not depend on the material before it deforms) has a vanishing
                # curvature and would otherwise get an unbounded step.
                floor = params.damping_floor * max(float(diagonal.max(initial=0.0)), 1e-300)
                scaling = np.maximum(diagonal, floor)
                rejections = 0
                steps = _StepSolver(objective, base, h, g, scaling, params)
                while rejections < params.max_rejections:
                    # The λ raised by the step limits carries on. (Raising it for one step only,
                    # a trust region, was measured on the coarse cylinders: 17 instead of 20
                    # iterations on the stretch and 28 instead of 35 on the bend, but no less CPU
                    # time, longer steps needing more Newton iterations, and the bend ended in a
                    # worse minimum, Hausdorff 6.5e-3 instead of 5.8e-3.)
                    step, damping, limited = steps.step(damping)
                    used = damping
                    predicted = -float(2.0 * g @ step + step @ h @ step)
                    # The Gauss–Newton model's relative decrease from its base, for the log.
                    predicted_decrease = predicted / base_value if base_value > 0 else 0.0
                    trial = objective.retract(base, step, linearization)
                    trial_value = objective.objective(trial) if trial is not None else float("inf")
                    if callback is not None:
                        callback({"trial": rejections, "objective": trial_value, "damping": used,
                                  "seconds": time.perf_counter() - start})
                    if (probe is not None and base is probe[0] and trial is not None and trial_value < base_value
                            and (off_rest is None or trial_value < off_rest[1])):
                        off_rest = (trial, trial_value, step, limited, used, predicted_decrease)
                    if trial is not None and trial_value < value:
                        gain = (base_value - trial_value) / predicted if predicted > 0 else 0.0
                        damping *= max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
                        growth = 2.0
                        accepted = (trial, trial_value, step, limited, used, predicted_decrease)
                        break
                    damping *= growth
                    growth *= 2.0
                    rejections += 1
                if accepted is not None:
                    break
                growth = 2.0
            if accepted is None and off_rest is not None and iterations == 0:
                # The rest shape is a stationary point without material sensitivities: its β
                # gradient is 0, and where the first inflation of the still-uniform frame moves
                # the shape away from the target every pressure gradient points below 0 too, so
                # no step from it lowers the objective. A shape that is to deform must leave it:
                # take the probe's best step even though it does not (yet) beat the rest shape.
                # (The corpus's twisted, expanding bar with stiff end caps stopped here.)
                accepted = off_rest
                damping = off_rest[4]
            if accepted is None and gradient_small:
                stop_reason = "gradient norm"
                break
            if accepted is None:
                stop_reason = "no step lowers the objective"
                break
            leaves_rest = accepted is off_rest
            trial, trial_value, step, limited, used, predicted_decrease = accepted
            decrease = (value - trial_value) / value if value > 0 else 0.0
            state, value = trial, trial_value
            iterations += 1
            log.append(_log_entry(objective, state, iterations, value, float(np.linalg.norm(step)), used,
                                  rejections, start))
            log[-1] |= {"decrease": decrease, "predicted_decrease": predicted_decrease}
            if callback is not None:
                callback(log[-1])
            bar.update(1)
            bar.set_postfix(objective=f"{value:.3e}", hausdorff=f"{max(log[-1]['hausdorff']):.2e}")
            # The gain alone decides, not the model's prediction too (MINPACK's ftol test, Moré
            # 1978): measured on the user corpus's ring, that doubled the iterations (9 -> 18)
            # and its printed design came out no closer (2.17e-2 against 2.03e-2;
            # benchmarks/README.md, "User-like meshes").
            if decrease < params.relative_decrease_tolerance and not limited and not leaves_rest:
                stop_reason = "relative decrease"
                break
    if iterations:
        # Trial equilibria are solved to trial_newton_tolerance; polish the final one.
        polished = objective.solve_state(state.logits, state.scaled_pressures, state.rotations, state.translations,
                                         [e.x for e in state.equilibria])
        if polished is not None:
            state, value = polished, objective.objective(polished)
    hausdorff = objective.hausdorff(state)
    seconds = time.perf_counter() - start
    result = _result(objective, state, value, iterations, stop_reason, log, seconds, indefinite, hausdorff)
    cpu_seconds = time.process_time() - cpu_start + objective.worker_cpu_seconds() - worker_cpu_start
    objective.close()  # the workers free this design's states now, not with some later request
    return dataclasses.replace(result, cpu_seconds=cpu_seconds)


def _linearization_point(objective: PneumaticObjective, state: State, params: OptimizeParams
                         ) -> tuple[State, float] | None:
    """A probe ``(state, objective)`` at a small pressure when every pressure is 0, else None.

    In the unloaded rest shape the equilibrium does not depend on the materials at all
    (∂x/∂β = 0), so the Gauss–Newton model there sees pressures only; when inflating a
    still-uniform frame first moves the shape away from the target (the gripper) the
    pressure is held at its bound and the iteration would stop at the rest shape. The probe
    (pressures ``probe_pressure`` E_soft, same β) has the material sensitivities; its step
    is accepted, like any other, only if it lowers the objective at the iterate.
    """
    if params.probe_pressure <= 0 or not objective.n_groups or np.any(state.scaled_pressures != 0):
        return None
    probe_pressure = min(params.probe_pressure, objective.scaled_pressure_bound)
    probe = objective.solve_state(state.logits, np.full_like(state.scaled_pressures, probe_pressure),
                                  state.rotations, state.translations, trial=True)
    if probe is None:
        return None
    return probe, objective.objective(probe)


class _StepSolver:
    """Damped Gauss–Newton steps with bounds and step limits, for every λ of one iteration.

    Bounds: |t| <= logit_bound (β within [sigmoid(-T), sigmoid(T)]) and
    0 <= gauge pressure <= max_pressure (chambers are inflated, never evacuated, as in the
    paper; the upper bound, off by default, is what the rig's supply delivers). An unknown at
    its bound whose gradient pushes it outwards is held (an active set), so that a saturated
    β, whose curvature vanishes, neither absorbs the step nor forces the damping up for
    everyone. Step limits: max |δt| <= max_logit_step and max |δq| <= max_pressure_step; a step
    beyond them is shortened by more damping (so it stays a damped Gauss–Newton step), not by
    rescaling.

    ``(H + λD)δ = -g`` is solved for any λ from one symmetric eigendecomposition of
    ``D^-1/2 H D^-1/2`` per iteration: each λ (limits, rejected trials) then costs two
    matrix-vector products instead of a dense factorization.
    """

    def __init__(self, objective: PneumaticObjective, state: State, h: NDArray[np.float64],
                 g: NDArray[np.float64], scaling: NDArray[np.float64], params: OptimizeParams) -> None:
        self.n_groups = objective.n_groups
        self.t = state.logits
        self.q = state.scaled_pressures.reshape(-1)
        self.params = params
        self.pressure_index = objective.pressure_indices()
        n = len(g)
        held = np.zeros(n, dtype=bool)
        bound = params.logit_bound
        gt = g[: self.n_groups]
        held[: self.n_groups] = ((self.t >= bound) & (gt < 0)) | ((self.t <= -bound) & (gt > 0))
        self.q_max = objective.scaled_pressure_bound
        gq = g[self.pressure_index]
        held[self.pressure_index] = ((self.q <= 0) & (gq > 0)) | ((self.q >= self.q_max) & (gq < 0))
        self.n = n
        self.free = np.flatnonzero(~held)
        self.inv_sqrt_d = 1.0 / np.sqrt(scaling[self.free])
        scaled = self.inv_sqrt_d[:, None] * h[np.ix_(self.free, self.free)] * self.inv_sqrt_d[None, :]
        eigenvalues, self.vectors = np.linalg.eigh(0.5 * (scaled + scaled.T))
        self.eigenvalues = np.maximum(eigenvalues, 0.0)  # J^T J is PSD; clip round-off
        self.projected_gradient = self.vectors.T @ (self.inv_sqrt_d * g[self.free])

    def raw(self, damping: float) -> NDArray[np.float64]:
        step = np.zeros(self.n)
        step[self.free] = -self.inv_sqrt_d * (self.vectors @ (self.projected_gradient / (self.eigenvalues + damping)))
        return step

    def step(self, damping: float) -> tuple[NDArray[np.float64], float, bool]:
        """``(step, damping, limited)``: the damping may be raised by the step limits (it carries
        on); ``limited`` says a limit shortened the step (its small decrease then says nothing
        about convergence)."""
        n_groups, bound, params = self.n_groups, self.params.logit_bound, self.params
        limited = False
        for _ in range(80):
            step = self.raw(damping)
            # Project onto the bounds.
            step[:n_groups] = np.clip(self.t + step[:n_groups], -bound, bound) - self.t
            step[self.pressure_index] = np.clip(self.q + step[self.pressure_index], 0.0, self.q_max) - self.q
            too_long = (float(np.max(np.abs(step[:n_groups]), initial=0.0)) > params.max_logit_step
                        or float(np.max(np.abs(step[self.pressure_index]), initial=0.0)) > params.max_pressure_step)
            if not too_long:
                break
            damping *= 2.0
            limited = True
        return step, damping, limited


def _log_entry(objective: PneumaticObjective, state: State, iteration: int, value: float, step: float,
               damping: float, rejections: int, start: float) -> dict[str, Any]:
    match, energy, strength = objective.objective_terms(state)
    return {
        "iteration": iteration, "objective": value, "match": match, "energy": energy, "strength": strength,
        "hausdorff": objective.hausdorff(state, objective.params.progress_hausdorff_samples),
        "step": step, "damping": damping,
        "rejected_steps": rejections,
        "newton_iterations": [int(e.newton_iterations) for e in state.equilibria],
        "pressures": objective.pressures(state).tolist(),
        "seconds": time.perf_counter() - start,
    }


def _result(objective: PneumaticObjective, state: State, value: float, iterations: int, stop_reason: str,
            log: list[dict[str, Any]], seconds: float, indefinite: int, hausdorff: list[float]) -> DesignResult:
    materials = objective.problem.materials
    match, energy, strength = objective.objective_terms(state)
    motions = []
    for j in range(objective.n_targets):
        transform = np.eye(4)
        transform[:3, :3] = state.rotations[j]
        transform[:3, 3] = objective.centre - state.rotations[j] @ objective.centre + \
            objective.length * state.translations[j]
        motions.append(transform)
    return DesignResult(
        beta=sigmoid(state.logits), group_modulus=materials.group_modulus(state.logits),
        tet_modulus=materials.tet_modulus(state.logits), tet_poisson=materials.tet_poisson(state.logits),
        pressures=objective.pressures(state),
        equilibrium_positions=tuple(e.x for e in state.equilibria),
        outer_positions=tuple(objective.outer_positions(state, j) for j in range(objective.n_targets)),
        rigid_motions=tuple(motions), hausdorff=tuple(hausdorff), objective=value,
        match_term=match, energy_term=energy, strength_term=strength, iterations=iterations, stop_reason=stop_reason,
        log=tuple(log), seconds=seconds, indefinite_factorizations=indefinite, n_unknowns=objective.n_unknowns)


# --- from a design mesh -------------------------------------------------------------------------

def anchored_outer_vertices(rest_outer: NDArray[np.float64], targets: tuple[NDArray[np.float64], ...],
                            tolerance: float = 1e-6) -> NDArray[np.bool_]:
    """``(n_outer,) bool``: vertices that no target moves by more than ``tolerance`` × bbox diagonal."""
    diagonal = float(np.linalg.norm(rest_outer.max(axis=0) - rest_outer.min(axis=0)))
    motion = np.max([np.linalg.norm(t - rest_outer, axis=1) for t in targets], axis=0)
    return motion <= tolerance * diagonal


def design_problem(design: Any, params: OptimizeParams = OptimizeParams(), mode: str = "frame",
                   fixed: NDArray[np.bool_] | None = None,
                   targets: tuple[NDArray[np.float64], ...] | None = None,
                   stretch_limit: StretchLimit | None = None) -> DesignProblem:
    """The :class:`DesignProblem` of a design mesh (``pneu_ros.design.design_mesh.DesignMesh``).

    Args:
        design: has ``mesh``, ``tet_kind`` (0 soft, 1 always-rigid, 2 frame), ``tet_group``,
            ``n_groups``, ``chamber_faces``, ``outer_faces``, ``targets``, ``target_names``,
            ``chamber_names``.
        mode: ``"frame"`` (one β per frame group, the paper's method), ``"homogeneous"`` (no
            material unknowns: frame tets are soft, Sec. 8's first question) or
            ``"full-space"`` (one β per k-means cluster of all tets that are not always-rigid,
            ``params.full_space_groups`` clusters, Sec. 8's baseline).
        fixed: ``(n_outer,)`` or ``(n,)`` anchored vertices; default: the design's ``fixed`` if
            it has one, else the outer vertices no target moves.
        targets: replace the design's targets (same shapes).
        stretch_limit: the strength penalty's allowed stretches (None: none, the paper's
            objective); :func:`pneu_ros.optimize.strength.stretch_limit` makes it of a palette.
    """
    mesh = design.mesh
    kind = np.asarray(design.tet_kind)
    targets = tuple(design.targets) if targets is None else tuple(targets)
    n_outer = len(targets[0])
    base = np.where(kind == KIND_RIGID, params.youngs_modulus_stiff, params.youngs_modulus_soft).astype(np.float64)
    if mode == "frame":
        group = np.asarray(design.tet_group, dtype=np.int64)
        n_groups = int(design.n_groups)
    elif mode == "homogeneous":
        group = np.full(mesh.n_tets, -1, dtype=np.int64)
        n_groups = 0
    elif mode == "full-space":
        group = np.full(mesh.n_tets, -1, dtype=np.int64)
        free = np.flatnonzero(kind != KIND_RIGID)
        centroids = mesh.vertices[mesh.tets[free]].mean(axis=1)
        group[free] = kmeans_groups(centroids, params.full_space_groups, params.seed)
        n_groups = int(group.max()) + 1
    else:
        raise InputError(f"mode: {mode!r} is not one of frame, homogeneous, full-space")
    materials = MaterialMap(base, group, n_groups, params.youngs_modulus_soft, params.youngs_modulus_stiff,
                            params.interpolation, params.poisson_ratio_soft, params.poisson_ratio_stiff)
    if fixed is None:
        fixed = getattr(design, "fixed", None)
    if fixed is None:
        fixed = anchored_outer_vertices(mesh.vertices[:n_outer], targets)
    fixed = np.asarray(fixed, dtype=bool)
    if len(fixed) == n_outer:
        fixed = np.concatenate([fixed, np.zeros(mesh.n_vertices - n_outer, dtype=bool)])
    return DesignProblem(mesh=mesh, chamber_faces=tuple(np.asarray(f, dtype=np.int64) for f in design.chamber_faces),
                         outer_faces=np.asarray(design.outer_faces, dtype=np.int64), targets=targets, fixed=fixed,
                         materials=materials, target_names=tuple(design.target_names),
                         chamber_names=tuple(design.chamber_names), stretch_limit=stretch_limit)


def optimize_design(design: Any, params: OptimizeParams = OptimizeParams(), fem_params: FemParams = FemParams(),
                    mode: str = "frame", quiet: bool = False, fixed: NDArray[np.bool_] | None = None
                    ) -> DesignResult:
    """Choose every frame group's material and every chamber's pressure per target (Sec. 5.2).

    See :func:`design_problem` for ``mode`` and ``fixed``; returns a :class:`DesignResult`.
    """
    return optimize_problem(design_problem(design, params, mode, fixed), params, fem_params, quiet)
