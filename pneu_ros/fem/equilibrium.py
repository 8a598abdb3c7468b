r"""Static equilibrium of a pressurised Neo-Hookean body by Newton's method (paper Sec. 5.1).

Minimizes :math:`E_\text{sys}(x) = E_\text{elas}(x) - \sum_i p_i V_i(x)` over the free dofs,
with gauge pressures :math:`p_i` (the atmospheric :math:`p_0 V_0` term cancels, see
:mod:`pneu_ros.fem.pneumatic`).

Each Newton step assembles the Hessian into a sparse pattern built once (tets plus chamber
triangles), restricts it to the free dofs by a precomputed gather, and factorizes it with
:class:`~pneu_ros.fem.linear_solvers.SparseSPDSolver` (symbolic analysis once, numeric
refactorization per step). Indefinite Hessians get :math:`+\tau I` (paper; Nocedal & Wright
Alg. 3.3) or per-tet eigenvalue projection first (``pd_strategy="project"``). The backtracking
line search rejects any step that inverts a tet (det F <= 0) or shrinks a tet's det F below
``max_det_shrink`` of its value (default 1/4), then asks for Armijo decrease.

Convergence: the relative force residual ``||∇E_sys|| / max(||f_elastic||, ||f_pressure||, floor)``
over the free dofs (the loads' norms over all dofs; ``floor = 1e-6 E L^2`` with ``L^3`` the
body volume) falls below ``newton_tolerance``.

Without fixed vertices the six rigid-body modes are removed by a 3-2-1 support (three
vertices, six coordinates): pressure and elastic forces are invariant under rigid motions, so
the supports carry no load at equilibrium and the deformed shape is unaffected. The result
is then rigidly aligned to the rest shape (least squares).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from .assembly import SparsePattern
from .elastic import ElasticModel, Projection
from .linear_solvers import NotPositiveDefiniteError, SparseSPDSolver
from .params import FemParams
from .pneumatic import chamber_volume, chamber_volume_gradient, check_chamber_faces, element_volume_hessians
from .quadratic import QuadraticModel, QuadraticTetMesh

#: The models the solver takes: the linear-tet elements' or the quadratic tets'.
Model = ElasticModel | QuadraticModel

# Below this |step * slope| relative to the energy scale, energy differences are round-off
# and the line search accepts the (non-inverting) step on the strength of the Newton model.
ROUNDOFF_ENERGY = 1e-11
# Smallest force scale, relative to E times the body's area scale, that the residual is
# measured against: it makes a load-free body count as converged at rest.
FORCE_FLOOR = 1e-6


@dataclasses.dataclass(frozen=True, eq=False)
class EquilibriumResult:
    """Outcome of an equilibrium solve.

    Attributes:
        x: ``(n, 3) float64`` deformed positions, m.
        converged: whether the relative residual reached the tolerance.
        newton_iterations: Newton steps taken (all load steps).
        residual: final relative force residual.
        residual_history: relative residual before each Newton step, and the final one.
        chamber_volumes: ``(c,) float64`` m^3 at ``x``.
        energy: E_elas at ``x``, J.
        system_energy: E_elas - sum p_i V_i at ``x``, J.
        max_shift: largest τ added to the Hessian, N/m (0 if never).
        seconds: wall time of the solve.
        initialization: how the first guess was made (``rest``, ``given``, ``laplacian``,
            ``untangled``, ``load_stepping``).
        nodes: for quadratic tets, ``(N, 3)`` positions of every node (``x`` holds the
            mesh vertices only); else None.
    """

    x: NDArray[np.float64]
    converged: bool
    newton_iterations: int
    residual: float
    residual_history: tuple[float, ...]
    chamber_volumes: NDArray[np.float64]
    energy: float
    system_energy: float = 0.0
    max_shift: float = 0.0
    seconds: float = 0.0
    initialization: str = "rest"
    nodes: NDArray[np.float64] | None = None


def _norm(vector: NDArray[np.float64]) -> float:
    """Euclidean norm without BLAS: a threaded ddot stalls badly on a busy machine."""
    return float(np.sqrt(np.einsum("i,i->", vector, vector)))


def rigid_support_dofs(vertices: NDArray[np.float64]) -> NDArray[np.int64]:
    """Six dofs (3-2-1 support) that remove rigid motions: ``(6,) int64`` dof indices."""
    centroid = vertices.mean(axis=0)
    a = int(np.argmax(np.linalg.norm(vertices - centroid, axis=1)))
    b = int(np.argmax(np.linalg.norm(vertices - vertices[a], axis=1)))
    ab = vertices[b] - vertices[a]
    c = int(np.argmax(np.linalg.norm(np.cross(ab, vertices - vertices[a]), axis=1)))
    normal = np.cross(ab, vertices[c] - vertices[a])
    if np.linalg.norm(normal) <= 1e-12 * np.linalg.norm(ab) ** 2:
        raise InputError("mesh: vertices are collinear; rigid modes cannot be removed")
    b_axes = [k for k in range(3) if k != int(np.argmax(np.abs(ab)))]
    c_axis = int(np.argmax(np.abs(normal)))
    return np.array([3 * a, 3 * a + 1, 3 * a + 2, 3 * b + b_axes[0], 3 * b + b_axes[1], 3 * c + c_axis])


def rigid_align(x: NDArray[np.float64], reference: NDArray[np.float64]) -> NDArray[np.float64]:
    """``x (n, 3)`` moved by the rotation and translation that best fit it onto ``reference``."""
    cx, cr = x.mean(axis=0), reference.mean(axis=0)
    u, _, vt = np.linalg.svd((x - cx).T @ (reference - cr))
    d = np.sign(np.linalg.det(u @ vt))
    rotation = u @ np.diag([1.0, 1.0, d]) @ vt
    return (x - cx) @ rotation + cr


class EquilibriumSolver:
    """Reusable Newton solver for one mesh, chamber set and support.

    Building it assembles the sparse pattern and the free-dof gather once; :meth:`solve`
    can then be called for many pressures, materials (``model=``) and warm starts. After a
    solve, :meth:`factorize_at` gives the factorized ``∂²E_sys/∂x²`` on the free dofs for
    implicit-function gradients (paper Appendix A).

    Args:
        model: the elastic model (its mesh defines the dofs): an :class:`ElasticModel` or a
            :class:`~pneu_ros.fem.quadratic.QuadraticModel`.
        chamber_faces: per chamber, ``(f, 3) int`` boundary triangles (mesh vertex ids).
        fixed: ``(n,) bool`` mask of vertices held at their initial positions, or None.
        backend: sparse solver backend (None: the best available).

    For quadratic tets the triangles, the mask and ``x0`` of :meth:`solve` are given over the
    tet mesh's vertices, as for the other elements, and lifted to the P2 nodes here; results
    give the vertices in ``x`` and every node in ``nodes``.
    """

    def __init__(self, model: Model, chamber_faces: Sequence[ArrayLike] = (),
                 fixed: ArrayLike | None = None, backend: str | None = None) -> None:
        self.model = model
        n = model.mesh.n_vertices
        self.quadratic_mesh = model.mesh if isinstance(model.mesh, QuadraticTetMesh) else None
        if self.quadratic_mesh is not None:
            chamber_faces = [self.quadratic_mesh.lift_faces(f) for f in chamber_faces]
            if fixed is not None:
                mask = np.asarray(fixed, dtype=bool).reshape(-1)
                if len(mask) != self.quadratic_mesh.n_corners:
                    raise InputError(f"fixed: mask has {len(mask)} entries, the mesh "
                                     f"{self.quadratic_mesh.n_corners} vertices")
                fixed = self.quadratic_mesh.lift_mask(mask)
        self.chamber_faces = [check_chamber_faces(f, n, f"chamber {k} faces") for k, f in enumerate(chamber_faces)]
        fixed_mask = np.zeros(n, dtype=bool) if fixed is None else np.asarray(fixed, dtype=bool).reshape(-1)
        if len(fixed_mask) != n:
            raise InputError(f"fixed: mask has {len(fixed_mask)} entries, the mesh {n} vertices")
        self.fixed_mask = fixed_mask
        self.removes_rigid_modes = not fixed_mask.any()
        constrained = np.zeros(3 * n, dtype=bool)
        if self.removes_rigid_modes:
            constrained[rigid_support_dofs(model.mesh.vertices)] = True
        else:
            constrained[(3 * np.flatnonzero(fixed_mask)[:, None] + np.arange(3)).ravel()] = True
        self.free_dofs = np.flatnonzero(~constrained)
        # Newton assembles the upper block triangle only: CHOLMOD reads one triangle, and each
        # tet then needs 10 of its 16 node-pair blocks. The full pattern is built on demand.
        self.upper_pattern = self._build_pattern(upper=True)
        self._full_pattern: SparsePattern | None = None
        self._gather, self._template = self.upper_pattern.submatrix_map(self.free_dofs)
        self.linear_solver = SparseSPDSolver(backend)

    # --- energies and derivatives ---------------------------------------------------------
    def _pressures(self, pressures: ArrayLike) -> NDArray[np.float64]:
        p = np.asarray(pressures, dtype=np.float64).reshape(-1)
        if len(p) != len(self.chamber_faces):
            raise InputError(f"pressures: got {len(p)} values for {len(self.chamber_faces)} chambers")
        if not np.all(np.isfinite(p)):
            raise InputError("pressures: must be finite (Pa, gauge)")
        return p

    def chamber_volumes(self, x: ArrayLike) -> NDArray[np.float64]:
        """``(c,)`` chamber volumes at ``x``, m^3."""
        return np.array([chamber_volume(x, f) for f in self.chamber_faces])

    def system_energy(self, x: ArrayLike, pressures: ArrayLike, model: Model | None = None) -> float:
        """E_elas - sum p_i V_i, J (+inf if a tet is inverted)."""
        model = model or self.model
        p = self._pressures(pressures)
        return model.energy(x) - float(p @ self.chamber_volumes(x)) if len(p) else model.energy(x)

    def forces(self, x: ArrayLike, pressures: ArrayLike, model: Model | None = None
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(∂E_elas/∂x, Σ p_i ∂V_i/∂x)``, each ``(3n,)`` N."""
        model = model or self.model
        p = self._pressures(pressures)
        elastic = model.gradient(x)
        pressure = np.zeros_like(elastic)
        for p_i, faces in zip(p, self.chamber_faces, strict=True):
            if p_i != 0.0:
                pressure += p_i * chamber_volume_gradient(x, faces)
        return elastic, pressure

    def _build_pattern(self, upper: bool) -> SparsePattern:
        sets, pairs = self.model.coupling_sets(upper)
        self._n_model_sets = len(sets)
        return SparsePattern(self.model.mesh.n_vertices, [*sets, *self.chamber_faces], upper=upper,
                             pairs=[*pairs, *([None] * len(self.chamber_faces))])

    @property
    def pattern(self) -> SparsePattern:
        """Full (both triangles) pattern of ``∂²E_sys/∂x²`` over all dofs, built on first use."""
        if self._full_pattern is None:
            self._full_pattern = self._build_pattern(upper=False)
        return self._full_pattern

    def _hessian_data(self, pattern: SparsePattern, x: ArrayLike, pressures: ArrayLike,
                      model: Model | None, projection: Projection) -> NDArray[np.float64]:
        model = model or self.model
        if model.element != self.model.element or model.mesh is not self.model.mesh:
            raise InputError(f"EquilibriumSolver: a {model.element!r} model on another mesh or element than "
                             f"the solver's {self.model.element!r} one")
        p = self._pressures(pressures)
        k = self._n_model_sets
        local: list[NDArray[np.float64] | None] = list(
            model.hessian_blocks(x, pattern.pairs[:k], pattern.upper, projection, reuse_buffer=True))
        for p_i, faces, (a, b) in zip(p, self.chamber_faces, pattern.pairs[k:], strict=True):
            local.append(-p_i * element_volume_hessians(x, faces)[:, a, b] if p_i != 0.0 else None)
        return pattern.assemble(local)

    def system_hessian_data(self, x: ArrayLike, pressures: ArrayLike, model: Model | None = None,
                            projection: Projection = "none") -> NDArray[np.float64]:
        """CSR data of ``∂²E_sys/∂x²`` (both triangles) over :attr:`pattern`, all dofs."""
        return self._hessian_data(self.pattern, x, pressures, model, projection)

    def upper_hessian_data(self, x: ArrayLike, pressures: ArrayLike, model: Model | None = None,
                           projection: Projection = "none") -> NDArray[np.float64]:
        """CSR data of the upper block triangle of ``∂²E_sys/∂x²`` over :attr:`upper_pattern`."""
        return self._hessian_data(self.upper_pattern, x, pressures, model, projection)

    def system_hessian(self, x: ArrayLike, pressures: ArrayLike, model: Model | None = None
                       ) -> sp.csr_matrix:
        """``∂²E_sys/∂x² (3n, 3n)`` CSR (both triangles), N/m: the paper's -K."""
        return self.pattern.matrix(self.system_hessian_data(x, pressures, model))

    def _reduced(self, data: NDArray[np.float64]) -> sp.csr_matrix:
        # Shares the template's index arrays (no copy per Newton step).
        reduced = sp.csr_matrix(self._template.shape)
        reduced.data = data[self._gather]
        reduced.indices = self._template.indices
        reduced.indptr = self._template.indptr
        reduced.has_sorted_indices = True
        return reduced

    def factorize_at(self, x: ArrayLike, pressures: ArrayLike, model: Model | None = None
                     ) -> SparseSPDSolver:
        """Factorize ``∂²E_sys/∂x²`` restricted to :attr:`free_dofs` at ``x`` (no shift).

        The returned solver solves with the free-dof block (``solve(B)`` for ``(f,)`` or
        ``(f, k)`` right-hand sides).

        Raises NotPositiveDefiniteError if ``x`` is not a stable equilibrium.
        """
        self.linear_solver.factorize(self._reduced(self.upper_hessian_data(x, pressures, model)))
        return self.linear_solver

    def pressure_tangent(self, x: ArrayLike, pressures: ArrayLike, direction: ArrayLike,
                         model: Model | None = None) -> NDArray[np.float64]:
        """``dx/ds (n, 3)`` m per Pa of the equilibrium ``x`` under gauge ``pressures + s·direction``.

        Differentiating ``∇E_elas(x) = Σ p_i ∇V_i(x)`` gives ``A dx/ds = Σ d_i ∇V_i`` with A the
        Hessian of E_sys at ``x`` (zero on constrained dofs): the first-order predictor of a
        pressure sweep. Raises NotPositiveDefiniteError if ``x`` is not a stable equilibrium.
        """
        points = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        d = self._pressures(direction)
        load = np.zeros(points.size)
        for d_i, faces in zip(d, self.chamber_faces, strict=True):
            if d_i != 0.0:
                load += d_i * chamber_volume_gradient(points, faces)
        solver = self.factorize_at(points, pressures, model)
        tangent = np.zeros(points.size)
        tangent[self.free_dofs] = solver.solve(load[self.free_dofs])
        return tangent.reshape(-1, 3)

    # --- Newton ---------------------------------------------------------------------------
    def solve(self, pressures: ArrayLike = (), x0: ArrayLike | None = None,
              params: FemParams = FemParams(), model: Model | None = None,
              initialization: str | None = None) -> EquilibriumResult:
        """Equilibrium under gauge ``pressures (c,)`` Pa from ``x0 (n, 3)`` (default: rest).

        Fixed vertices stay where ``x0`` puts them. Not converging within the iteration
        budget is reported (``converged=False``), not raised.
        """
        start = time.perf_counter()
        model = model or self.model
        p = self._pressures(pressures)
        rest = model.mesh.vertices
        x = (rest.copy() if x0 is None else np.array(x0, dtype=np.float64).reshape(-1, 3))
        if self.quadratic_mesh is not None and x0 is not None and len(x) == self.quadratic_mesh.n_corners:
            x = self.quadratic_mesh.lift_positions(x)
        if x.shape != rest.shape:
            raise InputError(f"x0: expected shape {rest.shape}, got {x.shape}")
        if not np.all(model.det_f(x) > 0):
            raise InputError(f"x0: {int(np.sum(~(model.det_f(x) > 0)))} tets are inverted or flat")
        history: list[float] = []
        iterations = 0
        max_shift = 0.0
        converged = False
        residual = float("nan")
        for step in range(1, params.load_steps + 1):
            p_step = p * (step / params.load_steps)
            x, step_iterations, residual, converged, shift = self._newton(x, p_step, model, params, history)
            iterations += step_iterations
            max_shift = max(max_shift, shift)
            if not converged:
                break
        if self.removes_rigid_modes:
            x = rigid_align(x, rest)
        volumes = self.chamber_volumes(x)
        energy = model.energy(x)
        nodes = None
        if self.quadratic_mesh is not None:
            nodes, x = x, x[:self.quadratic_mesh.n_corners]
        return EquilibriumResult(
            x=x, nodes=nodes, converged=converged, newton_iterations=iterations, residual=residual,
            residual_history=tuple(history), chamber_volumes=volumes, energy=energy,
            system_energy=energy - float(p @ volumes) if len(p) else energy, max_shift=max_shift,
            seconds=time.perf_counter() - start,
            initialization=initialization or ("rest" if x0 is None else "given"))

    def _relative_residual(self, x: NDArray[np.float64], p: NDArray[np.float64], model: Model
                           ) -> tuple[float, NDArray[np.float64]]:
        elastic, pressure = self.forces(x, p, model)
        gradient = elastic - pressure
        # Forces below FORCE_FLOOR * E * L^2 are round-off (e.g. the elastic force at rest).
        floor = FORCE_FLOOR * float(np.mean(model.youngs_modulus)) * float(model.rest_volumes.sum()) ** (2 / 3)
        scale = max(_norm(elastic), _norm(pressure), floor)
        return _norm(gradient[self.free_dofs]) / scale, gradient

    def _newton(self, x: NDArray[np.float64], p: NDArray[np.float64], model: Model,
                params: FemParams, history: list[float]
                ) -> tuple[NDArray[np.float64], int, float, bool, float]:
        free = self.free_dofs
        max_shift = 0.0
        residual, gradient = self._relative_residual(x, p, model)
        history.append(residual)
        for iteration in range(params.max_newton_iterations):
            if residual < params.newton_tolerance:
                return x, iteration, residual, True, max_shift
            shift = self._factorize_step(x, p, model, params)
            max_shift = max(max_shift, shift)
            g_free = gradient[free]
            direction = -self.linear_solver.solve(g_free)
            accepted = self._line_search(x, direction, g_free, p, model, params)
            if accepted is None:
                return x, iteration + 1, residual, False, max_shift
            x = accepted
            residual, gradient = self._relative_residual(x, p, model)
            history.append(residual)
        return x, params.max_newton_iterations, residual, residual < params.newton_tolerance, max_shift

    def _factorize_step(self, x: NDArray[np.float64], p: NDArray[np.float64], model: Model,
                        params: FemParams) -> float:
        """Factorize the exact Hessian if it is positive definite, else a corrected one.

        Trying the exact Hessian first keeps Newton's quadratic convergence near the
        solution, where it is positive definite; the correction (projection and/or τI)
        is used only on steps that need it. Returns the τ used (0 if none).
        """
        exact = self._reduced(self.upper_hessian_data(x, p, model))
        try:
            self.linear_solver.factorize(exact)
            return 0.0
        except NotPositiveDefiniteError:
            pass
        reduced = exact
        if params.pd_strategy == "project":
            reduced = self._reduced(self.upper_hessian_data(x, p, model, "project"))
            try:
                self.linear_solver.factorize(reduced)
                return 0.0
            except NotPositiveDefiniteError:
                pass
        return self._factorize_with_shift(reduced, params)

    def _factorize_with_shift(self, reduced: sp.csr_matrix, params: FemParams) -> float:
        shift = params.shift_initial * float(np.mean(np.abs(reduced.diagonal())))
        for _ in range(params.max_shift_attempts):
            try:
                self.linear_solver.factorize(reduced, shift=shift)
                return shift
            except NotPositiveDefiniteError:
                shift *= params.shift_growth
        raise NotPositiveDefiniteError(
            f"Newton: Hessian still indefinite after {params.max_shift_attempts} identity shifts "
            f"(last {shift:.3g} N/m)")

    def _line_search(self, x: NDArray[np.float64], direction: NDArray[np.float64], g_free: NDArray[np.float64],
                     p: NDArray[np.float64], model: Model, params: FemParams) -> NDArray[np.float64] | None:
        free = self.free_dofs
        energy0 = self.system_energy(x, p, model)
        slope = float(np.einsum("i,i->", g_free, direction))
        if not slope < 0:
            return None
        energy_scale = abs(model.energy(x)) + float(np.abs(p) @ self.chamber_volumes(x)) if len(p) else abs(energy0)
        alpha = 1.0
        flat = x.reshape(-1)
        # Floor on every tet's det F in the trial (see FemParams.max_det_shrink).
        det_floor = params.max_det_shrink * model.det_f(x) if params.max_det_shrink > 0 else None
        for _ in range(params.max_line_search_steps):
            trial = flat.copy()
            trial[free] += alpha * direction
            trial_x = trial.reshape(-1, 3)
            if det_floor is not None and np.any(model.det_f(trial_x) < det_floor):
                alpha *= params.backtrack
                continue
            energy = self.system_energy(trial_x, p, model)  # +inf if any tet inverts
            if np.isfinite(energy) and (energy <= energy0 + params.armijo * alpha * slope
                                        or -alpha * slope <= ROUNDOFF_ENERGY * energy_scale):
                return trial_x
            alpha *= params.backtrack
        return None


def uninverted_prediction(model: Model, x: NDArray[np.float64], change: NDArray[np.float64],
                          fractions: Sequence[float] = (1.0, 0.5, 0.25)) -> NDArray[np.float64]:
    """``x + f·change (n, 3)`` for the first fraction f that inverts no tet, else ``x``.

    A linear prediction can overshoot into inverted tets on a long step; a shorter one is
    still a better Newton start than the old shape.
    """
    for fraction in fractions:
        predicted = x + fraction * change
        if np.all(model.det_f(predicted) > 0):
            return predicted
    return x


def solve_equilibrium(model: Model, chamber_faces: Sequence[ArrayLike] = (), pressures: ArrayLike = (),
                      fixed: ArrayLike | None = None, x0: ArrayLike | None = None,
                      params: FemParams = FemParams(), backend: str | None = None) -> EquilibriumResult:
    """Equilibrium of ``model`` with gauge ``pressures (c,)`` Pa in the chambers.

    Args:
        model: elastic model; its mesh vertices are the rest shape.
        chamber_faces: per chamber, ``(f, 3)`` boundary triangles (indices into mesh vertices).
        pressures: ``(c,)`` Pa, gauge (relative to the atmosphere).
        fixed: ``(n,) bool`` vertices held at their ``x0`` positions; None or all False
            removes the six rigid modes instead.
        x0: ``(n, 3)`` m warm start (default: rest shape).
        params: solver settings.

    Returns:
        :class:`EquilibriumResult`.
    """
    solver = EquilibriumSolver(model, chamber_faces, fixed, backend)
    return solver.solve(pressures, x0, params)
