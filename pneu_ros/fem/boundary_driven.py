r"""Boundary-driven deformation (paper Sec. 4.1): interior vertices minimize E_elas while every
boundary vertex is held at a target position.

First guess: Laplacian smoothing of the displacement (uniform graph Laplacian over tet
edges, boundary displacements as Dirichlet data). If it inverts tets, they are untangled
by minimizing a regularized mean-ratio energy in the spirit of Escobar et al. (2003/2010):
for each tet :math:`\eta = \|F\|^2 / (3\, h(\sigma)^{2/3})` with :math:`\sigma = \det F` and
:math:`h(\sigma) = \frac12(\sigma + \sqrt{\sigma^2 + 4\delta^2})`, which stays finite and
smooth through inversion and pushes :math:`\sigma` positive; :math:`\delta` is shrunk
between rounds. Newton on E_elas finishes from there. If untangling fails, the boundary
displacement is applied in ``load_steps`` increments instead (reported in the result's
``initialization``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from ..errors import ConvergenceError, InputError
from .elastic import ElasticModel, _cofactor, _det3
from .equilibrium import EquilibriumResult, EquilibriumSolver
from .linear_solvers import SparseSPDSolver
from .params import FemParams

# Untangling target: every det F at least this (relative to the rest shape).
MIN_DET_F = 1e-3


def graph_laplacian(tets: NDArray[np.int64], n_vertices: int) -> sp.csr_matrix:
    """Uniform graph Laplacian ``(n, n)`` over the edges of ``tets``."""
    pairs = tets[:, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]].reshape(-1, 2)
    pairs = np.unique(np.sort(pairs, axis=1), axis=0)
    adjacency = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n_vertices, n_vertices))
    adjacency = (adjacency + adjacency.T).tocsr()
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    return (sp.diags(degree) - adjacency).tocsr()


class _LaplacianExtension:
    """The harmonic extension of boundary displacements, factorized once per mesh and boundary."""

    def __init__(self, model: ElasticModel, boundary_ids: NDArray[np.int64]) -> None:
        rest = model.mesh.vertices
        n = len(rest)
        laplacian = graph_laplacian(model.mesh.tets, n)
        self.boundary_ids = boundary_ids
        self.interior = np.setdiff1d(np.arange(n), boundary_ids)
        self.rest = rest
        self.coupling = laplacian[self.interior][:, boundary_ids]
        self.solver = None
        if len(self.interior):
            self.solver = SparseSPDSolver()
            self.solver.factorize(laplacian[self.interior][:, self.interior])

    def __call__(self, boundary_positions: NDArray[np.float64]) -> NDArray[np.float64]:
        x = self.rest.copy()
        x[self.boundary_ids] = boundary_positions
        if self.solver is None:
            return x
        displacement = boundary_positions - self.rest[self.boundary_ids]
        x[self.interior] = self.rest[self.interior] + self.solver.solve(-(self.coupling @ displacement))
        return x


def laplacian_guess(model: ElasticModel, boundary_ids: NDArray[np.int64],
                    boundary_positions: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rest shape plus the harmonic extension of the boundary displacement: ``(n, 3)`` m."""
    return _LaplacianExtension(model, np.asarray(boundary_ids, dtype=np.int64))(boundary_positions)


# Untangling works on the inverted tets' neighbourhood first: this many vertex rings around
# them are free, doubled each round that leaves tets inverted (then all free vertices).
UNTANGLE_RINGS = 3


def _vertex_rings(tets: NDArray[np.int64], n_vertices: int, seeds: NDArray[np.int64], rings: int,
                  allowed: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Vertices within ``rings`` tet-edge steps of ``seeds`` (only through ``allowed`` ones)."""
    tet_of_vertex = sp.csr_matrix((np.ones(tets.size, dtype=bool), (tets.ravel(), np.repeat(np.arange(len(tets)), 4))),
                                  shape=(n_vertices, len(tets)))
    region = np.zeros(n_vertices, dtype=bool)
    region[seeds] = True
    region &= allowed
    for _ in range(rings):
        touching = np.asarray(tet_of_vertex[np.flatnonzero(region)].sum(axis=0)).ravel() > 0
        grown = np.zeros(n_vertices, dtype=bool)
        grown[tets[touching].ravel()] = True
        grown &= allowed
        if np.array_equal(grown, region):
            break
        region = grown
    return np.flatnonzero(region)


def untangle(model: ElasticModel, x: NDArray[np.float64], free_vertices: NDArray[np.int64],
             rounds: int = 6) -> NDArray[np.float64]:
    """Move ``free_vertices`` until every tet has det F > MIN_DET_F (or the rounds run out).

    Each round minimizes the regularized mean-ratio energy over the free vertices near the
    inverted tets only (:data:`UNTANGLE_RINGS` rings, doubled per round, then all of them):
    the energy of a tet without a moving vertex is constant, so restricting the sum to the
    tets touching the moving vertices minimizes the same energy, at a cost set by the tangled
    region instead of the whole mesh.
    """
    from scipy.optimize import minimize

    tets = model.mesh.tets
    n_vertices = model.mesh.n_vertices
    allowed = np.zeros(n_vertices, dtype=bool)
    allowed[free_vertices] = True
    weights_all = model.rest_volumes / model.rest_volumes.mean()
    current = x.copy()
    rings: int | None = UNTANGLE_RINGS
    for _ in range(rounds):
        det = model.det_f(current)
        sigma_min = float(det.min())
        if sigma_min > MIN_DET_F:
            break
        delta2 = MIN_DET_F * (MIN_DET_F - sigma_min) + 1e-12
        seeds = np.unique(tets[det <= MIN_DET_F].ravel())
        moving = (_vertex_rings(tets, n_vertices, seeds, rings, allowed) if rings is not None
                  else np.flatnonzero(allowed))
        rings = None if rings is None or rings >= 4 * UNTANGLE_RINGS else 2 * rings
        if len(moving) == 0:
            break
        is_moving = np.zeros(n_vertices, dtype=bool)
        is_moving[moving] = True
        local = np.flatnonzero(is_moving[tets].any(axis=1))
        local_tets = tets[local]
        shape_gradients = model.shape_gradients[local]
        weights = weights_all[local]
        local_dofs = model.dofs[local].ravel()
        dofs = (3 * moving[:, None] + np.arange(3)).ravel()
        # Position of each local tet dof among the moving dofs (fixed dofs fall out of the scatter).
        slot = np.full(3 * n_vertices, len(dofs), dtype=np.int64)
        slot[dofs] = np.arange(len(dofs))
        local_slot = slot[local_dofs]
        base = current.reshape(-1).copy()

        # B023: objective is minimized right below, within this round, so the loop variables it
        # reads are this round's.
        def objective(free: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
            flat = base.copy()  # noqa: B023
            flat[dofs] = free  # noqa: B023
            corners = flat.reshape(-1, 3)[local_tets]  # noqa: B023
            f = np.matmul(corners.transpose(0, 2, 1), shape_gradients)  # noqa: B023
            sigma = _det3(f)
            root = np.sqrt(sigma**2 + 4.0 * delta2)  # noqa: B023
            # h = (sigma + root) / 2, written without the cancellation at sigma << 0 (where it
            # would round to 0 and the energy to inf during L-BFGS's trial steps).
            h = np.where(sigma >= 0, 0.5 * (sigma + root), 2.0 * delta2 / (root - sigma))  # noqa: B023
            norm2 = np.einsum("tij,tij->t", f, f)
            eta = norm2 / (3.0 * h ** (2.0 / 3.0))
            dh = h / root
            d_eta = (2.0 * f / (3.0 * h[:, None, None] ** (2.0 / 3.0))
                     - ((2.0 / 9.0) * norm2 * dh / h ** (5.0 / 3.0))[:, None, None] * _cofactor(f))
            element = weights[:, None, None] * np.matmul(shape_gradients, d_eta.transpose(0, 2, 1))  # noqa: B023
            gradient = np.bincount(local_slot, weights=element.ravel(), minlength=len(dofs) + 1)[:-1]  # noqa: B023
            # numpy's stub types bincount as intp, even with float weights.
            return float(np.sum(weights * eta)), gradient  # type: ignore[return-value]  # noqa: B023

        result = minimize(objective, base[dofs], jac=True, method="L-BFGS-B",
                          options={"maxiter": 2000, "gtol": 1e-12, "ftol": 1e-14})
        flat = current.reshape(-1).copy()
        flat[dofs] = result.x
        current = flat.reshape(-1, 3)
    return current


class BoundaryDrivenSolver:
    """Boundary-driven deformations of one mesh with one set of prescribed vertices, reused
    across many targets: the Laplacian factorization, the sparse pattern and the symbolic
    analysis of the Newton system are made once.

    Args:
        model: elastic model of the rest mesh.
        boundary_ids: ``(b,) int`` vertex ids to prescribe (for a mesh from
            :func:`~pneu_ros.mesh.tetrahedralize`, ``arange(len(outer_vertices))``).
        backend: sparse solver backend (None: the best available).

    Tets whose four vertices are all prescribed (``prescribed_tets (m,) bool``) are left out of
    :attr:`model` and so of the minimization; their energy is constant, so the deformation is
    the same, and the results' energies leave it out.
    """

    def __init__(self, model: ElasticModel, boundary_ids: ArrayLike, backend: str | None = None) -> None:
        ids = np.asarray(boundary_ids, dtype=np.int64).reshape(-1)
        n = model.mesh.n_vertices
        if len(ids) == 0 or ids.min() < 0 or ids.max() >= n or len(np.unique(ids)) != len(ids):
            raise InputError(f"boundary_ids: must be distinct vertex ids in [0, {n})")
        self.boundary_ids = ids
        fixed = np.zeros(n, dtype=bool)
        fixed[ids] = True
        # A tet whose four vertices are all prescribed has a constant energy, so leaving it out
        # of the minimization is exact. It must be left out: TetGen leaves such "ear" tets across
        # nearly flat patches of the surface, and a target that makes the patch slightly concave
        # flips them, which no interior vertex can undo (splitting one at its centroid does not
        # help either: the four children's signed volumes add up to the parent's).
        self.prescribed_tets: NDArray[np.bool_] = np.all(fixed[model.mesh.tets], axis=1)
        if self.prescribed_tets.any():
            model = model.restricted_to(~self.prescribed_tets)
        self.model = model
        self.free_vertices = np.flatnonzero(~fixed)
        self.equilibrium = EquilibriumSolver(model, (), fixed, backend)
        self._extension: _LaplacianExtension | None = None

    def laplacian_guess(self, boundary_positions: NDArray[np.float64]) -> NDArray[np.float64]:
        """Rest shape plus the harmonic extension of the boundary displacement: ``(n, 3)`` m."""
        if self._extension is None:
            self._extension = _LaplacianExtension(self.model, self.boundary_ids)
        return self._extension(boundary_positions)

    def solve(self, boundary_positions: ArrayLike, params: FemParams = FemParams(),
              x0: ArrayLike | None = None) -> EquilibriumResult:
        """Minimize E_elas over the interior with the boundary at ``boundary_positions (b, 3)`` m.

        ``x0``: optional ``(n, 3)`` warm start for the interior (boundary entries are
        overwritten). Returns an :class:`EquilibriumResult` (no chambers) whose
        ``initialization`` tells how the first guess was made.
        """
        model, ids, solver = self.model, self.boundary_ids, self.equilibrium
        free_vertices = self.free_vertices
        positions = np.asarray(boundary_positions, dtype=np.float64).reshape(-1, 3)
        n = model.mesh.n_vertices
        if len(ids) != len(positions):
            raise InputError(f"boundary_positions: {len(positions)} rows for {len(ids)} boundary ids")
        if not np.all(np.isfinite(positions)):
            raise InputError("boundary_positions: must be finite")
        if x0 is not None:
            guess = np.array(x0, dtype=np.float64).reshape(-1, 3)
            if guess.shape != (n, 3):
                raise InputError(f"x0: expected shape {(n, 3)}, got {guess.shape}")
            guess[ids] = positions
            initialization = "given"
        else:
            guess = self.laplacian_guess(positions)
            initialization = "laplacian"
        if not np.all(model.det_f(guess) > 0):
            guess = untangle(model, guess, free_vertices, params.untangle_rounds)
            initialization = "untangled"
        if np.all(model.det_f(guess) > 0):
            return solver.solve((), guess, params, initialization=initialization)

        # Untangling failed: walk the boundary from rest to the target in increments.
        rest = model.mesh.vertices
        x = rest.copy()
        steps = max(params.load_steps, 8)
        iterations = 0
        history: list[float] = []
        result = None
        for step in range(1, steps + 1):
            trial = x.copy()
            trial[ids] = rest[ids] + (positions - rest[ids]) * (step / steps)
            # Move the interior with the Laplacian extension of this increment, untangling if needed.
            increment = self.laplacian_guess(trial[ids]) - self.laplacian_guess(x[ids])
            trial[free_vertices] = x[free_vertices] + increment[free_vertices]
            if not np.all(model.det_f(trial) > 0):
                trial = untangle(model, trial, free_vertices, params.untangle_rounds)
            det = model.det_f(trial)
            if not np.all(det > 0):
                x, y, z = (1e3 * trial[model.mesh.tets[int(np.argmin(det))]].mean(axis=0)).tolist()
                raise ConvergenceError(f"boundary-driven deformation: {int(np.sum(det <= 0))} inverted tets at load "
                                       f"step {step}/{steps} could not be untangled (the worst at ({x:.1f}, {y:.1f}, "
                                       f"{z:.1f}) mm: does the target fold or pinch there?)")
            result = solver.solve((), trial, params, initialization="load_stepping")
            iterations += result.newton_iterations
            history.extend(result.residual_history)
            x = result.x
        assert result is not None
        return EquilibriumResult(x=result.x, converged=result.converged, newton_iterations=iterations,
                                 residual=result.residual, residual_history=tuple(history),
                                 chamber_volumes=result.chamber_volumes, energy=result.energy,
                                 system_energy=result.system_energy, max_shift=result.max_shift,
                                 seconds=result.seconds, initialization="load_stepping")


def solve_boundary_driven(model: ElasticModel, boundary_ids: ArrayLike, boundary_positions: ArrayLike,
                          params: FemParams = FemParams(), x0: ArrayLike | None = None,
                          backend: str | None = None) -> EquilibriumResult:
    """Minimize E_elas over interior vertices with ``boundary_ids`` held at ``boundary_positions``.

    Args:
        model: elastic model of the rest mesh.
        boundary_ids: ``(b,) int`` vertex ids to prescribe (for a mesh from
            :func:`~pneu_ros.mesh.tetrahedralize`, ``arange(len(outer_vertices))``).
        boundary_positions: ``(b, 3)`` m target positions.
        x0: optional ``(n, 3)`` warm start for the interior (boundary entries are overwritten).

    Returns:
        :class:`EquilibriumResult` (no chambers) with ``initialization`` telling how the
        first guess was made. For many targets on one mesh, reuse a
        :class:`BoundaryDrivenSolver` instead.
    """
    ids = np.asarray(boundary_ids, dtype=np.int64).reshape(-1)
    positions = np.asarray(boundary_positions, dtype=np.float64).reshape(-1, 3)
    if len(ids) != len(positions):
        raise InputError(f"boundary_positions: {len(positions)} rows for {len(ids)} boundary ids")
    return BoundaryDrivenSolver(model, ids, backend).solve(positions, params, x0)
