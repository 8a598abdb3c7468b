r"""The pneumatic design objective, its equilibria and its implicit-function Jacobian (Sec. 5.2, App. A).

Unknowns (one vector θ): a logit :math:`t_g` per material group (β = sigmoid(t)), and per
target j one scaled gauge pressure :math:`q^{(j)}_c = p^{(j)}_c / E_\text{soft}` per chamber. When
no vertex is anchored the body floats: it is held by a 3-2-1 support (which carries no load)
and each target gets six rigid-motion unknowns (a rotation increment ω and a translation τ,
in units of L) that place the simulated shape against the target, since a free body's
placement is not determined by its pressures.

Objective, dimensionless (this is the unit scaling that keeps the two terms commensurate):

.. math::
    \Phi = \sum_j \underbrace{\sum_b \tilde s_b \,\lVert x^{(j)}_b - X^{(j)}_b\rVert^2 / L^2}
                             _{\tilde W^{(j)}_\text{match}}
         + \alpha \sum_j \Bigl(\underbrace{E_\text{elas}(x^{(j)}_\text{eq}) / (E_\text{soft} V)}
                                          _{\tilde E^{(j)}}\Bigr)^2,

with L the rest outer surface's bounding-box diagonal, :math:`\tilde s_b = s_b / A` the paper's
vertex areas (one third of the one-ring) over the total area A, and V the material volume.
So :math:`\tilde W` is the area-mean squared distance in units of L² (the paper's W_match is
:math:`A L^2 \tilde W`) and :math:`\tilde E` the mean energy density in units of E_soft; both are
O(strain²). Φ is the squared norm of a residual vector r (per target: 3·#bvert weighted
position errors and one energy entry), which Gauss–Newton / Levenberg–Marquardt needs.

Jacobian at equilibrium (Appendix A). With :math:`A = \partial^2 E_\text{sys}/\partial x^2` (the
paper's :math:`-K`, *unprojected*, on the free dofs):
:math:`\partial x/\partial p_c = A^{-1}\,\partial V_c/\partial x` and
:math:`\partial x/\partial t_g = -A^{-1} \sum_{\text{tet}\in g}
(\partial\nabla E_\text{elas}/\partial E_\text{tet})\, dE_g/dt_g`,
where the sum over a group comes from ``ElasticModel.material_derivatives`` with each tet's
dE/dt and dν/dt (exact for either element). A is factorized at most once per target per iteration (usually not at all:
the equilibrium solve's last Newton factorization is reused, see :meth:`_newton_factor`), and
all right-hand sides are solved as one block. Only the upper triangle is assembled (CHOLMOD
reads one). If A is indefinite (an unstable equilibrium) a general LU is used instead and
the event is counted.
"""

from __future__ import annotations

import dataclasses
import itertools
import weakref
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import scipy.sparse as sp
from scipy.spatial.transform import Rotation
from numpy.typing import NDArray

from ..errors import InputError
from ..fem.elastic import ElasticModel
from ..fem.equilibrium import EquilibriumResult, EquilibriumSolver, uninverted_prediction
from ..fem.linear_solvers import NotPositiveDefiniteError, SparseSPDSolver
from ..fem.params import FemParams
from ..fem.pneumatic import chamber_volume_gradient
from ..fem.stress import largest_stretch_gradient, principal_stretches
from ..mesh.tetmesh import TetMesh
from .materials import MaterialMap
from .metrics import bbox_diagonal, hausdorff_distance, vertex_areas
from .params import OptimizeParams
from .target_workers import TargetWorkers, available_cores, shared_workers

if TYPE_CHECKING:
    from .strength import StretchLimit

# Columns of the block right-hand side solved at once; bounds the dense block's memory.
BLOCK_COLUMNS = 512
# Names of objectives and states in the target workers, never reused within a process.
_NAMES = itertools.count()


def target_process_count(params: OptimizeParams, n_targets: int, n_tets: int) -> int:
    """How many worker processes solve the targets side by side; 1: all in this process.

    ``params.target_processes`` 0 (auto) takes one per target up to the cores, for a mesh of at
    least ``params.parallel_min_tets`` tets (below it, starting the workers costs more than they
    save); a number > 0 is taken as is (at most one per target).
    """
    if n_targets < 2 or params.target_processes == 1:
        return 1
    if params.target_processes == 0:
        return min(n_targets, available_cores()) if n_tets >= params.parallel_min_tets else 1
    return min(params.target_processes, n_targets)


@dataclasses.dataclass(frozen=True, eq=False)
class DesignProblem:
    """What the optimizer needs of a design mesh.

    Attributes:
        mesh: the design tet mesh, m; its first ``n_outer`` vertices are the outer surface's.
        chamber_faces: per chamber, ``(f, 3) int64`` wall triangles (mesh vertex ids).
        outer_faces: ``(f, 3) int64`` outer surface triangles (ids < n_outer).
        targets: K arrays ``(n_outer, 3)`` m, the target positions of the outer vertices.
        fixed: ``(n,) bool`` anchored vertices (held at rest), or None / all False: floating.
        materials: the material variables.
        target_names, chamber_names: names for output.
        stretch_limit: each tet's allowed stretch (:class:`pneu_ros.optimize.strength.StretchLimit`),
            which the objective penalizes beyond; None: no strength term (the paper).
    """

    mesh: TetMesh
    chamber_faces: tuple[NDArray[np.int64], ...]
    outer_faces: NDArray[np.int64]
    targets: tuple[NDArray[np.float64], ...]
    fixed: NDArray[np.bool_] | None
    materials: MaterialMap
    target_names: tuple[str, ...] = ()
    chamber_names: tuple[str, ...] = ()
    stretch_limit: StretchLimit | None = None

    def __post_init__(self) -> None:
        if not self.targets:
            raise InputError("design: needs at least one target")
        if not self.chamber_faces:
            raise InputError("design: needs at least one chamber")
        n_outer = len(self.targets[0])
        for k, target in enumerate(self.targets):
            if target.shape != (n_outer, 3):
                raise InputError(f"target {k}: expected shape ({n_outer}, 3), got {target.shape}")
        if n_outer > self.mesh.n_vertices or int(np.max(self.outer_faces)) >= n_outer:
            raise InputError("design: outer faces must index the first n_outer mesh vertices")
        if self.fixed is not None and len(self.fixed) != self.mesh.n_vertices:
            raise InputError(f"fixed: mask has {len(self.fixed)} entries, the mesh {self.mesh.n_vertices} vertices")

    @property
    def n_outer(self) -> int:
        return int(len(self.targets[0]))


class Factorization(Protocol):
    """A factorized equilibrium Hessian on the free dofs: :class:`SparseSPDSolver` or a copy of its factor."""

    def solve(self, rhs: NDArray[np.float64]) -> NDArray[np.float64]: ...


@dataclasses.dataclass
class State:
    """A point of the optimization: unknowns and the equilibria they give (mutable, internal)."""

    logits: NDArray[np.float64]          # (G,)
    scaled_pressures: NDArray[np.float64]  # (K, C)  p / E_soft
    rotations: NDArray[np.float64]       # (K, 3, 3)
    translations: NDArray[np.float64]    # (K, 3) in units of L
    equilibria: list[EquilibriumResult]
    model: ElasticModel
    # Per target, the factorized equilibrium Hessian left by the Newton solve (or None).
    factors: list[Factorization | None] = dataclasses.field(default_factory=list)
    # With target workers: the name under which they keep their copies of this state.
    key: int | None = None


def rotation_from_vector(omega: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation exp([ω]×), ``(3, 3)``, for a rotation vector ``omega (3,)`` (rad)."""
    return np.asarray(Rotation.from_rotvec(omega).as_matrix(), dtype=np.float64)


class _FactorCopy:
    """A CHOLMOD factor kept beyond the solver that made it (``solve(B)`` like SparseSPDSolver)."""

    def __init__(self, factor: Any) -> None:  # a sksparse.cholmod Factor (untyped)
        self._factor = factor

    def solve(self, rhs: NDArray[np.float64]) -> NDArray[np.float64]:
        b = np.asarray(rhs, dtype=np.float64)
        return np.asarray(self._factor(b)).reshape(b.shape)


class _GeneralSolver:
    """LU fallback for an indefinite (but nonsingular) equilibrium Hessian."""

    def __init__(self, matrix: sp.spmatrix) -> None:
        from scipy.sparse.linalg import splu

        self._lu = splu(sp.csc_matrix(matrix))

    def solve(self, rhs: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(self._lu.solve(np.asarray(rhs, dtype=np.float64))).reshape(np.shape(rhs))


@dataclasses.dataclass(frozen=True, eq=False)
class RightHandSides:
    """One target's material and pressure derivatives at its equilibrium.

    Attributes:
        material: ``(f, G)`` sparse, N: -∂(∇E_elas)/∂t on the free dofs.
        pressure: ``(f, C)`` N: ∂(Σ p_c ∇V_c)/∂q_c on the free dofs.
        energy: ``(G,)`` J: ∂E_elas/∂t at fixed positions.
    """

    material: sp.csc_matrix
    pressure: NDArray[np.float64]
    energy: NDArray[np.float64]


@dataclasses.dataclass
class Linearization:
    """The Gauss–Newton model at a state: ``H = J^T J``, ``g = J^T r`` and what predicts x."""

    hessian: NDArray[np.float64]
    gradient: NDArray[np.float64]
    factors: list[Factorization]
    rhs: list[RightHandSides]
    indefinite: int
    # With target workers: the state linearized (the workers keep its factors and right-hand sides).
    key: int | None = None


class PneumaticObjective:
    """Residuals, equilibria and Jacobians of the design objective for one :class:`DesignProblem`."""

    def __init__(self, problem: DesignProblem, params: OptimizeParams = OptimizeParams(),
                 fem_params: FemParams = FemParams(), backend: str | None = None) -> None:
        self.problem = problem
        self.params = params
        self.fem_params = fem_params
        self.trial_fem_params = dataclasses.replace(
            fem_params, max_newton_iterations=min(fem_params.max_newton_iterations, params.trial_newton_iterations),
            newton_tolerance=max(fem_params.newton_tolerance, params.trial_newton_tolerance))
        mesh = problem.mesh
        mat = problem.materials
        self.n_groups = mat.n_groups
        self.n_targets = len(problem.targets)
        self.n_chambers = len(problem.chamber_faces)
        self.n_outer = problem.n_outer
        t0 = np.full(self.n_groups, np.log(params.initial_beta) - np.log1p(-params.initial_beta))
        self.model = ElasticModel(mesh, mat.tet_modulus(t0), mat.tet_poisson(t0), fem_params.lame, fem_params.element)
        fixed = problem.fixed
        self.floating = fixed is None or not np.any(fixed)
        self.solver = EquilibriumSolver(self.model, problem.chamber_faces, None if self.floating else fixed, backend)
        # A floating body stays on its load-free 3-2-1 support; the rigid unknowns place it.
        self.solver.removes_rigid_modes = False
        self.n_rigid = 6 if self.floating else 0
        rest_outer = mesh.vertices[: self.n_outer]
        self.length = bbox_diagonal(rest_outer)
        areas = vertex_areas(rest_outer, problem.outer_faces, self.n_outer)
        self.weights = areas / areas.sum()
        self.sqrt_weights = np.sqrt(self.weights)
        self.energy_scale = params.youngs_modulus_soft * float(mesh.volumes.sum())
        self.pressure_scale = params.youngs_modulus_soft
        self.centre = rest_outer.mean(axis=0)
        free = self.solver.free_dofs
        position = np.full(3 * mesh.n_vertices, -1, dtype=np.int64)
        position[free] = np.arange(len(free))
        self.free = free
        self.free_position = position
        self.stretch_limit = problem.stretch_limit
        self.n_match = 3 * self.n_outer + 1  # rows of a target's residual before the strength rows
        self.boundary_position = position[: 3 * self.n_outer]  # free index of each outer dof, -1 if fixed
        self.boundary_free = self.boundary_position >= 0
        # The Jacobian's factorizations read one triangle: assemble the upper one only.
        self.gather, self.template = self.solver.upper_pattern.submatrix_map(free)
        self.indicator = mat.indicator
        self.linear_solvers = [SparseSPDSolver(backend) for _ in range(self.n_targets)]
        self.target_diagonals = [bbox_diagonal(t) for t in problem.targets]
        self.backend = backend
        self.n_processes = target_process_count(params, self.n_targets, mesh.n_tets)
        self._workers: TargetWorkers | None = None
        self._uid = next(_NAMES)

    # --- target workers ---------------------------------------------------------------------
    def _remote(self) -> TargetWorkers | None:
        """The target workers with this problem loaded (started on first use), or None: serial."""
        if self.n_processes < 2:
            return None
        if self._workers is not None and self._workers.broken:
            # Stopped (a worker died, or a request was interrupted): its states are gone with it;
            # load the problem into new workers.
            self._workers = None
        if self._workers is None:
            workers = shared_workers(self.n_processes)
            workers.broadcast("load", self._uid, self.problem, self.params, self.fem_params, self.backend)
            weakref.finalize(self, workers.release, "drop", self._uid)
            self._workers = workers
        return self._workers

    def worker_cpu_seconds(self) -> float:
        """CPU time, s, of the target workers so far (0 without them; they start here if they are
        to). They are shared: this counts every objective's work in them, also another thread's."""
        workers = self._remote()
        return float(sum(workers.broadcast("cpu"))) if workers is not None else 0.0

    def close(self) -> None:
        """Free this objective and its states in the target workers now, not with the next request
        (the objective stays usable: it loads itself again if it is used)."""
        workers, self._workers = self._workers, None
        if workers is not None and not workers.broken:
            workers.release("drop", self._uid)
            workers.broadcast("count")  # any request carries the releases
            self._uid = next(_NAMES)  # its states are gone: never name them again

    def _worker_of(self, j: int) -> int:
        assert self._workers is not None
        return j % self._workers.n_workers

    def _jobs(self, items: Sequence[Any]) -> dict[int, list[Any]]:
        """``items`` (one per target) grouped by the worker that solves each target."""
        jobs: dict[int, list[Any]] = {}
        for j, item in enumerate(items):
            jobs.setdefault(self._worker_of(j), []).append(item)
        return jobs

    def _remote_state(self, workers: TargetWorkers, key: int, replies: dict[int, Any], logits: NDArray[np.float64],
                      scaled_pressures: NDArray[np.float64], rotations: NDArray[np.float64],
                      translations: NDArray[np.float64]) -> State | None:
        """The state the workers solved under ``key``, or None (and the key released) if one failed."""
        solved = dict(pair for reply in replies.values() for pair in reply)
        equilibria = [solved[j] for j in range(self.n_targets)]
        if any(e is None for e in equilibria):
            workers.release("forget", self._uid, key)
            return None
        state = State(logits, scaled_pressures, rotations, translations, equilibria, self.material_model(logits),
                      [None] * self.n_targets, key)
        weakref.finalize(state, workers.release, "forget", self._uid, key)
        return state

    # --- layout of θ ------------------------------------------------------------------------
    @property
    def n_local(self) -> int:
        """Columns of one target's Jacobian block: groups, its pressures, its rigid motion."""
        return self.n_groups + self.n_chambers + self.n_rigid

    @property
    def n_unknowns(self) -> int:
        return self.n_groups + self.n_targets * (self.n_chambers + self.n_rigid)

    def columns(self, j: int) -> NDArray[np.int64]:
        """Global unknown indices of target j's local Jacobian columns."""
        own = self.n_groups + j * (self.n_chambers + self.n_rigid) + np.arange(self.n_chambers + self.n_rigid)
        return np.concatenate([np.arange(self.n_groups), own])

    @property
    def scaled_pressure_bound(self) -> float:
        """Upper bound of a scaled pressure p / E_soft (``params.max_pressure``; inf when 0)."""
        return self.params.max_pressure / self.pressure_scale if self.params.max_pressure > 0 else float("inf")

    def pressure_indices(self) -> NDArray[np.int64]:
        """Global unknown indices of the scaled pressures, in ``(K, C)`` C order."""
        base = self.n_groups + np.arange(self.n_targets)[:, None] * (self.n_chambers + self.n_rigid)
        return (base + np.arange(self.n_chambers)[None, :]).reshape(-1)

    # --- states -----------------------------------------------------------------------------
    def initial_state(self, logits: NDArray[np.float64] | None = None,
                      pressures: NDArray[np.float64] | None = None,
                      guesses: Sequence[NDArray[np.float64] | None] | None = None) -> State:
        """The start: β = initial_beta (or ``logits``), pressures 0 Pa (or ``pressures (K, C)`` Pa);
        the equilibria warm-started from ``guesses`` (per target ``(n, 3)`` m; from rest, Newton may
        not reach a large pressure)."""
        t = (np.full(self.n_groups, np.log(self.params.initial_beta) - np.log1p(-self.params.initial_beta))
             if logits is None else np.asarray(logits, dtype=np.float64).copy())
        q = (np.zeros((self.n_targets, self.n_chambers)) if pressures is None
             else np.asarray(pressures, dtype=np.float64).reshape(self.n_targets, self.n_chambers)
                  / self.pressure_scale)
        if np.any(q < 0) or np.any(q > self.scaled_pressure_bound):
            raise InputError(f"optimize: initial pressures must lie in [0, optimize.max_pressure = "
                             f"{self.params.max_pressure:g}] Pa gauge")
        state = self.solve_state(t, q, np.tile(np.eye(3), (self.n_targets, 1, 1)), np.zeros((self.n_targets, 3)),
                                 guesses)
        if state is None:
            raise InputError("optimize: the initial equilibria did not converge")
        return state

    def solve_state(self, logits: NDArray[np.float64], scaled_pressures: NDArray[np.float64],
                    rotations: NDArray[np.float64], translations: NDArray[np.float64],
                    guesses: Sequence[NDArray[np.float64] | None] | None = None, trial: bool = False
                    ) -> State | None:
        """Equilibria for the unknowns (warm-started from ``guesses``); None if any fails.

        ``trial=True`` uses the smaller Newton budget and looser tolerance of a trial step.
        """
        workers = self._remote()
        if workers is not None:
            key = next(_NAMES)
            jobs = self._jobs([(j, None if guesses is None else guesses[j]) for j in range(self.n_targets)])
            replies = workers.run({w: ("solve", (self._uid, key, logits, scaled_pressures, job, trial))
                                   for w, job in jobs.items()})
            return self._remote_state(workers, key, replies, logits, scaled_pressures, rotations, translations)
        model = self.material_model(logits)
        fem_params = self.trial_fem_params if trial else self.fem_params
        equilibria = []
        factors: list[Factorization | None] = []
        for j in range(self.n_targets):
            guess = None if guesses is None else guesses[j]
            pressures = scaled_pressures[j] * self.pressure_scale
            result = self._solve_one(model, pressures, guess, fem_params)
            if result is None:
                return None
            equilibria.append(result)
            factors.append(self._newton_factor(result))
        return State(logits, scaled_pressures, rotations, translations, equilibria, model, factors)

    def material_model(self, logits: NDArray[np.float64]) -> ElasticModel:
        """The elastic model with each tet's E and ν at the group logits ``logits (G,)``."""
        materials = self.problem.materials
        return self.model.with_material(materials.tet_modulus(logits), materials.tet_poisson(logits))

    def _newton_factor(self, result: EquilibriumResult) -> Factorization | None:
        """A copy of the last Newton factorization of ``result``'s solve, if it can stand in for
        the Hessian at the equilibrium.

        Newton's last factorization is at the iterate before the final step, which moved x by
        about the square root of the final residual: the Jacobian it gives differs from the exact one by
        that order (far below what the Gauss–Newton step needs) and saves one assembly and
        factorization per target and iteration. Not used if the step was shifted (τI) or if
        no Newton step was taken (then :meth:`_factorize` factorizes at x).
        """
        solver = self.solver.linear_solver
        factor = getattr(solver, "_factor", None)
        if (not self.params.reuse_newton_factorization or result.newton_iterations < 1 or result.max_shift > 0
                or solver.backend != "cholmod" or factor is None):
            return None
        return _FactorCopy(factor.copy())

    def _solve_one(self, model: ElasticModel, pressures: NDArray[np.float64],
                   guess: NDArray[np.float64] | None, fem_params: FemParams) -> EquilibriumResult | None:
        if not np.any(pressures):
            # The rest shape is stress free: with no load it is the equilibrium (and a
            # relative residual would only compare round-off with round-off).
            rest = model.mesh.vertices.copy()
            return EquilibriumResult(x=rest, converged=True, newton_iterations=0, residual=0.0,
                                     residual_history=(0.0,), chamber_volumes=self.solver.chamber_volumes(rest),
                                     energy=0.0)
        if guess is not None and not np.all(model.det_f(guess) > 0):
            guess = None
        try:
            result = self.solver.solve(pressures, guess, fem_params, model=model)
        except NotPositiveDefiniteError:
            return None
        return result if result.converged else None

    def outer_positions(self, state: State, j: int) -> NDArray[np.float64]:
        """``(n_outer, 3)`` m: target j's simulated outer surface, rigidly placed."""
        x = state.equilibria[j].x[: self.n_outer]
        return (x - self.centre) @ state.rotations[j].T + self.centre + self.length * state.translations[j]

    # --- objective ----------------------------------------------------------------------------
    def residuals(self, state: State) -> list[NDArray[np.float64]]:
        """Per target, ``(3*n_outer + 1 + a,)``: weighted position errors / L, then sqrt(α)·Ẽ, then
        the strength rows of its a over-stretched tets (:meth:`strength_rows`; none without a limit)."""
        return [self.residual(state, j) for j in range(self.n_targets)]

    def residual(self, state: State, j: int) -> NDArray[np.float64]:
        """Target j's part of :meth:`residuals`."""
        error = (self.outer_positions(state, j) - self.problem.targets[j]) / self.length
        match = (self.sqrt_weights[:, None] * error).ravel()
        energy = np.sqrt(self.params.alpha) * state.equilibria[j].energy / self.energy_scale
        return np.concatenate([match, [energy], self.strength_rows(state, j)[1]])

    def objective_terms(self, state: State) -> tuple[float, float, float]:
        """``(Σ W̃_match, α Σ Ẽ², the strength term)`` at ``state``."""
        residuals = self.residuals(state)
        n = self.n_match
        match = float(sum(r[: n - 1] @ r[: n - 1] for r in residuals))
        energy = float(sum(r[n - 1] ** 2 for r in residuals))
        strength = float(sum(r[n:] @ r[n:] for r in residuals))
        return match, energy, strength

    def strength_rows(self, state: State, j: int, derivatives: bool = False,
                      tets: NDArray[np.int64] | None = None
                      ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64] | None,
                                 sp.csr_matrix | None]:
        """Target j's strength residuals: ``(tets (a,), r (a,), ∂r/∂x (a, 12) or None, ∂r/∂t (a, G) or None)``.

        A tet whose largest principal stretch λ uses more than its allowed strain λ_allow - 1
        (``problem.stretch_limit``) gives the row r = sqrt(w v / V) (u - 1), u = (λ - 1) /
        (λ_allow - 1), with w ``params.strength_weight`` and v / V its share of the volume: a
        volume-weighted hinge, so one over-stretched tet at a stiff-soft corner (a stress
        singularity of the mesh, not of the object) weighs what its volume does. ∂r/∂x is per
        corner dof of the tet (corner-major, xyz-minor); ∂r/∂t is the limit's own dependence on
        the groups' moduli. ``tets`` evaluates these tets' rows instead, over-stretched or not
        (for finite-difference checks across the hinge's active set).
        """
        empty = np.zeros(0, dtype=np.int64)
        if self.stretch_limit is None or self.params.strength_weight <= 0:
            return empty, np.zeros(0), (np.zeros((0, 12)) if derivatives else None), (
                sp.csr_matrix((0, self.n_groups)) if derivatives else None)
        model = state.model
        x = state.equilibria[j].x
        modulus = model.youngs_modulus
        allowed, slope = self.stretch_limit.allowed(modulus)
        deformation = model.deformation_gradients(x)
        stretch = principal_stretches(deformation)[:, -1]
        strain_allowed = allowed - 1.0
        with np.errstate(invalid="ignore", divide="ignore"):
            used = np.where(np.isfinite(allowed), (stretch - 1.0) / strain_allowed, 0.0)
        tets = np.flatnonzero(used > 1.0) if tets is None else np.asarray(tets, dtype=np.int64)
        volumes = model.rest_volumes
        scale = np.sqrt(self.params.strength_weight * volumes[tets] / float(volumes.sum()))
        residual = scale * (used[tets] - 1.0)
        if not derivatives:
            return tets, residual, None, None
        _, gradient = largest_stretch_gradient(deformation[tets], model.rest_inverse[tets])
        d_x = (scale / strain_allowed[tets])[:, None] * gradient.reshape(len(tets), 12)
        if self.n_groups:
            d_modulus, _ = self.problem.materials.tet_derivatives(state.logits)
            d_log_modulus = -scale * (stretch[tets] - 1.0) / strain_allowed[tets] ** 2 * slope[tets] / modulus[tets]
            d_t = sp.csr_matrix(sp.diags(d_log_modulus) @ d_modulus[tets])
        else:
            d_t = sp.csr_matrix((len(tets), 0))
        return tets, residual, d_x, d_t

    def objective(self, state: State) -> float:
        return float(sum(r @ r for r in self.residuals(state)))

    def hausdorff(self, state: State, samples: int | None = None) -> list[float]:
        """Per target, the sampled symmetric Hausdorff distance over the target's bbox diagonal.

        ``samples`` points per surface besides the vertices (default ``params.hausdorff_samples``).
        """
        faces = self.problem.outer_faces
        n = self.params.hausdorff_samples if samples is None else samples
        return [hausdorff_distance(self.outer_positions(state, j), faces, target, faces,
                                   n, self.params.seed, self.target_diagonals[j])
                for j, target in enumerate(self.problem.targets)]

    # --- Jacobian -------------------------------------------------------------------------------
    def _factorize(self, j: int, state: State, exact: bool = False) -> tuple[Factorization, bool]:
        reused = state.factors[j] if not exact and state.factors else None
        if reused is not None:
            return reused, False
        p = state.scaled_pressures[j] * self.pressure_scale
        data = self.solver.upper_hessian_data(state.equilibria[j].x, p, state.model)
        reduced = self.template.copy()
        reduced.data = data[self.gather]
        solver = self.linear_solvers[j]
        try:
            solver.factorize(reduced)
            return solver, False
        except NotPositiveDefiniteError:
            # ``reduced`` holds the upper triangle; LU needs the whole matrix.
            full = reduced + sp.triu(reduced, k=1, format="csr").T
            return _GeneralSolver(full), True

    def _right_hand_sides(self, j: int, state: State) -> RightHandSides:
        """``∂f/∂t`` (sparse, free dofs x G), ``∂f/∂q`` (dense, free dofs x C) and ``∂E_elas/∂t`` (G,)
        for target j."""
        x = state.equilibria[j].x
        if self.n_groups:
            d_modulus, d_poisson = self.problem.materials.tet_derivatives(state.logits)
            force, energy = state.model.material_derivatives(x, d_modulus, d_poisson)
            material = -sp.csc_matrix(force[self.free])
        else:
            material = sp.csc_matrix((len(self.free), 0))
            energy = np.zeros(0)
        pressure = np.column_stack([chamber_volume_gradient(x, f)[self.free] * self.pressure_scale
                                    for f in self.problem.chamber_faces])
        return RightHandSides(material, pressure, energy)

    def target_jacobian(self, j: int, state: State, factor: Factorization,
                        rhs: RightHandSides) -> NDArray[np.float64]:
        """Target j's residual Jacobian ``(3*n_outer + 1 + a, n_local)`` over :meth:`columns`."""
        material, pressure = rhs.material, rhs.pressure
        x = state.equilibria[j].x
        n_sens = self.n_groups + self.n_chambers
        tets, _, strength_dx, strength_dt = self.strength_rows(state, j, derivatives=True)
        assert strength_dx is not None and strength_dt is not None
        n = self.n_match
        jac = np.zeros((n + len(tets), self.n_local))
        corner_free = self.free_position[state.model.dofs[tets]]  # -1: a fixed dof, whose sensitivity is 0
        rotation = state.rotations[j]
        elastic_gradient = state.model.gradient(x)[self.free]
        rows = self.boundary_position[self.boundary_free]
        row_weight = (np.repeat(self.sqrt_weights, 3) / self.length)[self.boundary_free]
        energy_factor = np.sqrt(self.params.alpha) / self.energy_scale
        for start in range(0, n_sens, BLOCK_COLUMNS):
            stop = min(start + BLOCK_COLUMNS, n_sens)
            block = np.empty((len(self.free), stop - start))
            m_stop = min(stop, self.n_groups)
            if start < m_stop:
                block[:, : m_stop - start] = material[:, start:m_stop].toarray()
            if stop > self.n_groups:
                lo = max(start, self.n_groups)
                block[:, lo - start:] = pressure[:, lo - self.n_groups: stop - self.n_groups]
            sensitivity = factor.solve(block)  # dx/dθ on the free dofs
            outer = np.zeros((3 * self.n_outer, stop - start))
            outer[self.boundary_free] = sensitivity[rows] * row_weight[:, None]
            # The rigid placement rotates the sensitivities with the shape.
            outer = np.einsum("ik,vkc->vic", rotation, outer.reshape(self.n_outer, 3, -1)).reshape(3 * self.n_outer, -1)
            jac[: n - 1, start:stop] = outer
            jac[n - 1, start:stop] = energy_factor * (elastic_gradient @ sensitivity)
            if len(tets):
                corner_sensitivity = np.where((corner_free >= 0)[:, :, None], sensitivity[corner_free], 0.0)
                jac[n:, start:stop] = np.einsum("ak,akc->ac", strength_dx, corner_sensitivity)
        if self.n_groups:
            jac[n - 1, : self.n_groups] += energy_factor * rhs.energy
            if len(tets):
                jac[n:, : self.n_groups] += strength_dt.toarray()
        if self.n_rigid:
            z = (x[: self.n_outer] - self.centre) @ rotation.T
            weight = self.sqrt_weights[:, None] / self.length
            for k in range(3):
                axis = np.zeros(3)
                axis[k] = 1.0
                jac[: n - 1, n_sens + k] = (weight * np.cross(axis, z)).ravel()
                shift = np.zeros((self.n_outer, 3))
                shift[:, k] = self.length
                jac[: n - 1, n_sens + 3 + k] = (weight * shift).ravel()
        return jac

    def linearize(self, state: State) -> tuple[Linearization, list[NDArray[np.float64]]]:
        """Factorize once per target, solve all right-hand sides, and form ``J^T J`` and ``J^T r``."""
        n = self.n_unknowns
        hessian = np.zeros((n, n))
        gradient = np.zeros(n)
        factors, rhs_list = [], []
        indefinite = 0
        residuals = self.residuals(state)
        workers = self._remote()
        if workers is not None:
            if state.key is None:
                raise ValueError("linearize: this state was not solved by the target workers")
            # The residuals go along: the workers need them for Jᵀr and need not compute them again.
            jobs = self._jobs(list(enumerate(residuals)))
            replies = workers.run({w: ("linearize", (self._uid, state.key, state.rotations, state.translations, job))
                                   for w, job in jobs.items()})
            for j, block, block_gradient, was_indefinite in (item for reply in replies.values() for item in reply):
                cols = self.columns(j)
                hessian[np.ix_(cols, cols)] += block
                gradient[cols] += block_gradient
                indefinite += int(was_indefinite)
            return Linearization(hessian, gradient, [], [], indefinite, state.key), residuals
        for j in range(self.n_targets):
            factor, was_indefinite = self._factorize(j, state)
            indefinite += int(was_indefinite)
            rhs = self._right_hand_sides(j, state)
            jac = self.target_jacobian(j, state, factor, rhs)
            cols = self.columns(j)
            hessian[np.ix_(cols, cols)] += jac.T @ jac
            gradient[cols] += jac.T @ residuals[j]
            factors.append(factor)
            rhs_list.append(rhs)
        return Linearization(hessian, gradient, factors, rhs_list, indefinite), residuals

    def jacobian(self, state: State) -> NDArray[np.float64]:
        """The full residual Jacobian ``(K*(3*n_outer+1), n_unknowns)`` (for tests and small problems),
        from a factorization at the equilibrium itself (exact)."""
        blocks = []
        for j in range(self.n_targets):
            factor, _ = self._factorize(j, state, exact=True)
            jac = self.target_jacobian(j, state, factor, self._right_hand_sides(j, state))
            full = np.zeros((jac.shape[0], self.n_unknowns))
            full[:, self.columns(j)] = jac
            blocks.append(full)
        return np.vstack(blocks)

    # --- steps ----------------------------------------------------------------------------------
    def split(self, step: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                         NDArray[np.float64], NDArray[np.float64]]:
        """``(δt (G,), δq (K, C), δω (K, 3), δτ (K, 3))`` of a step of θ."""
        dt = step[: self.n_groups]
        rest = step[self.n_groups:].reshape(self.n_targets, self.n_chambers + self.n_rigid)
        dq = rest[:, : self.n_chambers]
        if self.n_rigid:
            return dt, dq, rest[:, self.n_chambers: self.n_chambers + 3], rest[:, self.n_chambers + 3:]
        zeros = np.zeros((self.n_targets, 3))
        return dt, dq, zeros, zeros

    def retract(self, state: State, step: NDArray[np.float64], linearization: Linearization | None = None
                ) -> State | None:
        """The state at θ ⊕ step, its equilibria warm-started from the linear prediction."""
        dt, dq, domega, dtau = self.split(step)
        rotations = np.stack([rotation_from_vector(domega[j]) @ state.rotations[j] for j in range(self.n_targets)])
        logits, scaled_pressures = state.logits + dt, state.scaled_pressures + dq
        translations = state.translations + dtau
        workers = self._remote()
        if workers is not None and linearization is not None:
            if linearization.key is None or linearization.key != state.key:
                raise ValueError("retract: the linearization is not this state's")
            key = next(_NAMES)
            replies = workers.run({w: ("retract", (self._uid, state.key, key, logits, scaled_pressures, dt, dq, job))
                                   for w, job in self._jobs(range(self.n_targets)).items()})
            return self._remote_state(workers, key, replies, logits, scaled_pressures, rotations, translations)
        guesses: list[NDArray[np.float64] | None] = []
        for j in range(self.n_targets):
            x = state.equilibria[j].x
            if linearization is None:
                guesses.append(x)
                continue
            guesses.append(self.predicted_positions(x, linearization.factors[j], linearization.rhs[j], dt, dq[j]))
        return self.solve_state(logits, scaled_pressures, rotations, translations, guesses,
                                trial=linearization is not None)

    def predicted_positions(self, x: NDArray[np.float64], factor: Factorization, rhs: RightHandSides,
                            dt: NDArray[np.float64], dq: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(n, 3)`` m: one target's equilibrium ``x`` moved by the linear prediction
        (∂x/∂θ)·δ of the step ``dt (G,)``, ``dq (C,)``, shortened until no tet inverts."""
        load = rhs.material @ dt + rhs.pressure @ dq
        change = np.zeros(x.size)
        change[self.free] = factor.solve(load)
        return uninverted_prediction(self.model, x, change.reshape(-1, 3))

    def pressures(self, state: State) -> NDArray[np.float64]:
        """``(K, C)`` gauge pressures, Pa."""
        return state.scaled_pressures * self.pressure_scale
