r"""Quadratic (10-node, P2) Neo-Hookean tetrahedra: the reference element for forward solves.

The linear and nodal-pressure tets (:mod:`pneu_ros.fem.elastic`) have one deformation gradient
per tet. Their error is O(h²) in the cavity volume (4-6 % on issue 16's thick sphere at 20-30k
tets, whatever the Poisson ratio), and with two or three tets through a wall they are far too
stiff in bending (56 % too little inflation on the bench cylinder at 12.7k tets; docs/fem.md).
A quadratic tet has a linear F inside each element and converges a full order faster. It costs
about 7x the unknowns (one node per edge as well as per vertex) and a far denser factor, which
is too much inside the optimizer's loop, so it is used where one accurate forward solve
matters: ``pneu simulate --element quadratic_mean_dilatation``, and the converged references
of the tests and benchmarks (``benchmarks/bench_reference.py`` for a design).

Geometry is straight-sided (the edge nodes start at the edge midpoints), so the rest shape is
exactly the tet mesh's; the chamber surfaces become 6-node triangles (see
:mod:`pneu_ros.fem.pneumatic`) that curve as they deform.

Two ways of integrating the energy (``element=``; the mean-dilatation one is the default):

* ``"quadratic"``: the paper's energy density (eq. 1) at the 4-point Gauss rule, which
  integrates the small-strain stiffness exactly. At ν = 0.49 it locks a little (λ/μ ≈ 50).
* ``"quadratic_mean_dilatation"``: the deviatoric part at the 4 points, the volumetric part
  :math:`\frac\lambda2\log^2\bar J` once per tet, with :math:`\bar J` the Gauss-point mean of
  J. That is the energy form of the P2-P0 mixed element, which is inf-sup stable, so it does
  not lock.

Both have exact gradients and Hessians. With :math:`g_a` the shape-function gradients at a
Gauss point, :math:`q_a = F^{-T} g_a` and weight :math:`w\,\mathrm{vol}`, a point adds
:math:`w\,\mathrm{vol}\,[\mu (g_a\cdot g_b)\delta_{ik} + c_2\, q_{bi} q_{ak} + c_3\, q_{ai} q_{bk}]`
to the 30x30 element Hessian; the mean-dilatation form adds
:math:`\mathrm{vol}\,\lambda\,(1-\log\bar J)/\bar J^2\; d_a d_b^T` with
:math:`d_a = \partial\bar J/\partial x_a = \sum_q w_q J_q q_a`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..mesh.tetmesh import TetMesh, edge_matrices, signed_tet_volumes
from .assembly import SparsePattern
from .elastic import (ELEMENTS, QUADRATIC_ELEMENTS, ElasticModel, Projection, TetModelBase, _cofactor, _det3,
                      lame_parameters, per_tet_material)

# Local edges of a tet; edge e's node is local node 4 + e.
TET_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]], dtype=np.int64)
# 4-point Gauss rule on the tet (degree 2), barycentric coordinates; weights 1/4 each.
_GAUSS_A, _GAUSS_B = 0.5854101966249685, 0.1381966011250105
GAUSS_POINTS = np.full((4, 4), _GAUSS_B) + np.eye(4) * (_GAUSS_A - _GAUSS_B)
GAUSS_WEIGHTS = np.full(4, 0.25)
# Tets per chunk of the Hessian kernel (temporaries of 55 x 9 x chunk doubles stay in cache).
CHUNK = 512


def shape_function_derivatives(barycentric: NDArray[np.float64]) -> NDArray[np.float64]:
    """``dN_a/dλ_k (10, 4)`` of the P2 shape functions at one point of barycentric coordinates λ.

    Corner a: N = λ_a (2λ_a - 1); edge (i, j): N = 4 λ_i λ_j.
    """
    out = np.zeros((10, 4))
    for a in range(4):
        out[a, a] = 4.0 * barycentric[a] - 1.0
    for e, (i, j) in enumerate(TET_EDGES):
        out[4 + e, i] = 4.0 * barycentric[j]
        out[4 + e, j] = 4.0 * barycentric[i]
    return out


class QuadraticTetMesh:
    """The P2 nodes of a :class:`TetMesh`: its vertices, then one node per edge at its midpoint.

    Attributes:
        linear: the tet mesh it was built from.
        vertices: ``(N, 3) float64`` m, rest positions of all nodes (N = vertices + edges).
        tets: ``(m, 10) int64``: the four corners, then the nodes of :data:`TET_EDGES`.
        n_vertices: N (the solver's node count).
        n_corners: the linear mesh's vertex count; nodes below it are its vertices.
        edges: ``(E, 2) int64`` sorted vertex pairs; edge e has node n_corners + e.
    """

    def __init__(self, mesh: TetMesh) -> None:
        self.linear = mesh
        n = mesh.n_vertices
        local = mesh.tets[:, TET_EDGES]  # (m, 6, 2)
        pairs = np.sort(local.reshape(-1, 2), axis=1)
        keys, inverse = np.unique(pairs[:, 0] * n + pairs[:, 1], return_inverse=True)
        self._edge_keys = keys
        self.edges = np.stack([keys // n, keys % n], axis=1)
        self.n_corners = n
        self.vertices = np.concatenate([mesh.vertices, mesh.vertices[self.edges].mean(axis=1)])
        self.tets = np.concatenate([mesh.tets, n + inverse.reshape(-1, 6)], axis=1)
        self.region = mesh.region
        self.n_vertices = len(self.vertices)
        self.n_tets = mesh.n_tets

    def edge_nodes(self, a: NDArray[np.int64], b: NDArray[np.int64]) -> NDArray[np.int64]:
        """Node ids of the edges (a, b) (vertex ids, any order); InputError if one is not an edge."""
        low, high = np.minimum(a, b), np.maximum(a, b)
        keys = low * self.n_corners + high
        index = np.searchsorted(self._edge_keys, keys)
        index = np.minimum(index, len(self._edge_keys) - 1)
        if not np.all(self._edge_keys[index] == keys):
            raise InputError("chamber faces: a triangle edge is not an edge of the tet mesh")
        return self.n_corners + index

    def lift_faces(self, faces: ArrayLike) -> NDArray[np.int64]:
        """6-node triangles ``(f, 6)`` (corners, then edges 01, 12, 20) of triangles ``(f, 3)``."""
        f = np.asarray(faces, dtype=np.int64)
        if f.ndim != 2 or f.shape[1] != 3:
            raise InputError(f"chamber faces: expected an (f, 3) array, got shape {f.shape}")
        mids = [self.edge_nodes(f[:, i], f[:, (i + 1) % 3]) for i in range(3)]
        return np.concatenate([f, np.stack(mids, axis=1)], axis=1)

    def lift_mask(self, mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Per-node mask from a per-vertex one: an edge node is set when both its ends are."""
        return np.concatenate([mask, mask[self.edges[:, 0]] & mask[self.edges[:, 1]]])

    def lift_positions(self, x: ArrayLike) -> NDArray[np.float64]:
        """``(N, 3)`` node positions with the edge nodes at the midpoints of vertex positions ``x (n, 3)``."""
        points = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        if len(points) != self.n_corners:
            raise InputError(f"positions: expected {self.n_corners} x 3 values, got shape {points.shape}")
        return np.concatenate([points, points[self.edges].mean(axis=1)])


class QuadraticModel(TetModelBase):
    """Neo-Hookean P2 tets with per-tet E and ν; the interface of :class:`ElasticModel` that
    :class:`~pneu_ros.fem.equilibrium.EquilibriumSolver` uses, over the P2 nodes.

    Args:
        mesh: the linear tet mesh (its vertices are the rest shape).
        youngs_modulus: E, Pa, scalar or ``(m,)``.
        poisson_ratio: ν, scalar or ``(m,)``, in (-1, 0.5).
        lame: ``"paper"`` or ``"standard"`` (see :func:`lame_parameters`).
        element: one of :data:`QUADRATIC_ELEMENTS`.

    Positions are ``(N, 3)`` or ``(3N,)`` over :attr:`mesh` (a :class:`QuadraticTetMesh`).
    """

    mesh: QuadraticTetMesh

    def __init__(self, mesh: TetMesh, youngs_modulus: ArrayLike, poisson_ratio: ArrayLike = 0.49,
                 lame: str = "paper", element: str = "quadratic_mean_dilatation") -> None:
        if element not in QUADRATIC_ELEMENTS:
            raise InputError(f"fem.element: {element!r} is not one of {', '.join(QUADRATIC_ELEMENTS)}")
        self.element = element
        self.lame = lame
        self.mean_dilatation = element == "quadratic_mean_dilatation"
        self.mesh = QuadraticTetMesh(mesh)
        self.rest_volumes = signed_tet_volumes(mesh.vertices, mesh.tets)
        if np.any(self.rest_volumes <= 0):
            raise InputError(f"tet mesh: {int(np.sum(self.rest_volumes <= 0))} tets have non-positive rest volume")
        dm_inv = np.linalg.inv(edge_matrices(mesh.vertices, mesh.tets))
        linear_gradients = np.concatenate([-dm_inv.sum(axis=1, keepdims=True), dm_inv], axis=1)  # (m, 4, 3)
        derivatives = np.stack([shape_function_derivatives(point) for point in GAUSS_POINTS])  # (Q, 10, 4)
        # g[q, t, a] = Σ_k dN_a/dλ_k ∇λ_k: (Q, m, 10, 3); the element is affine, so ∇λ is constant.
        self.shape_gradients = np.einsum("qak,tkj->qtaj", derivatives, linear_gradients)
        self._gradients_soa = np.ascontiguousarray(self.shape_gradients.transpose(0, 2, 3, 1))  # (Q, 10, 3, m)
        self.weights = GAUSS_WEIGHTS
        m = mesh.n_tets
        self.dofs = (3 * self.mesh.tets[:, :, None] + np.arange(3)).reshape(m, 30)
        self._pattern: SparsePattern | None = None
        self._set_material(youngs_modulus, poisson_ratio)

    def _set_material(self, youngs_modulus: ArrayLike, poisson_ratio: ArrayLike) -> None:
        e, nu = per_tet_material(youngs_modulus, poisson_ratio, self.mesh.n_tets)
        self.youngs_modulus = e
        self.poisson_ratio = nu
        self.mu, self.lam = lame_parameters(e, nu, self.lame)

    def coupling_sets(self, upper: bool
                      ) -> tuple[list[NDArray[np.int64]], list[tuple[NDArray[np.int64], NDArray[np.int64]] | None]]:
        """The Hessian's one element set: the 10-node tets."""
        return [self.mesh.tets], [None]

    # --- kinematics -----------------------------------------------------------------------
    def deformation_gradients(self, x: ArrayLike) -> NDArray[np.float64]:
        """``F (Q, m, 3, 3)`` at every tet's Gauss points."""
        nodes = self._positions(x)[self.mesh.tets]  # (m, 10, 3)
        return np.einsum("tai,qtaj->qtij", nodes, self.shape_gradients)

    def _jacobians(self, f: NDArray[np.float64]) -> NDArray[np.float64]:
        return _det3(f.reshape(-1, 3, 3)).reshape(f.shape[:2])

    def det_f(self, x: ArrayLike) -> NDArray[np.float64]:
        """``(m,)`` the smallest det F over each tet's Gauss points (and of J̄ for mean dilatation)."""
        j = self._jacobians(self.deformation_gradients(x))
        smallest = j.min(axis=0)
        if self.mean_dilatation:
            smallest = np.minimum(smallest, self.weights @ j)
        return smallest

    # --- kernels ----------------------------------------------------------------------------
    def _evaluate(self, x: ArrayLike) -> dict[str, NDArray[Any]]:
        # Float arrays by name, and the bool mask "bad" of inverted tets.
        f = self.deformation_gradients(x)
        j = self._jacobians(f)
        bad = ~np.all(j > 0, axis=0)
        safe_j = np.where(j > 0, j, 1.0)
        log_j = np.log(safe_j)
        vol_w = self.weights[:, None] * self.rest_volumes[None, :]  # (Q, m)
        energy = np.sum(vol_w * (0.5 * self.mu * (np.einsum("qtij,qtij->qt", f, f) - 3.0) - self.mu * log_j), axis=0)
        out = {"f": f, "j": safe_j, "log_j": log_j, "bad": bad, "vol_w": vol_w}
        if self.mean_dilatation:
            j_bar = self.weights @ safe_j
            bad |= ~(j_bar > 0)
            log_j_bar = np.log(np.where(j_bar > 0, j_bar, 1.0))
            energy = energy + self.rest_volumes * 0.5 * self.lam * log_j_bar**2
            out["j_bar"], out["log_j_bar"] = j_bar, log_j_bar
        else:
            energy = energy + np.sum(vol_w * 0.5 * self.lam * log_j**2, axis=0)
        out["energy"] = np.where(bad, np.inf, energy)
        out["bad"] = bad
        return out

    def _refuse_inverted(self, bad: NDArray[np.bool_]) -> None:
        if bad.any():
            raise InputError(f"positions: {int(bad.sum())} tets are inverted or flat (det F <= 0)")

    def _stress_terms(self, ev: dict[str, NDArray[Any]]) -> tuple[NDArray[np.float64], ...]:
        """``(H (Q, m, 3, 3), π (Q, m))``: F^{-T} and the volumetric stress factor of P = μ(F - H) + π H."""
        f = ev["f"]
        h = (_cofactor(f.reshape(-1, 3, 3)) / ev["j"].reshape(-1)[:, None, None]).reshape(f.shape)
        if self.mean_dilatation:
            # ∂/∂F_q of vol λ/2 log² J̄ = vol λ (log J̄ / J̄) w_q J_q H_q, per unit vol w_q.
            pi = (self.lam * ev["log_j_bar"] / ev["j_bar"])[None, :] * ev["j"]
        else:
            pi = self.lam[None, :] * ev["log_j"]
        return h, pi

    def energy(self, x: ArrayLike) -> float:
        """E_elas (J); +inf if any Gauss point is inverted."""
        ev = self._evaluate(x)
        return float("inf") if ev["bad"].any() else float(ev["energy"].sum())

    def energy_per_tet(self, x: ArrayLike) -> NDArray[np.float64]:
        return self._evaluate(x)["energy"]

    def gradient(self, x: ArrayLike) -> NDArray[np.float64]:
        """∂E_elas/∂x ``(3N,)`` N."""
        ev = self._evaluate(x)
        self._refuse_inverted(ev["bad"])
        h, pi = self._stress_terms(ev)
        stress = self.mu[None, :, None, None] * (ev["f"] - h) + pi[:, :, None, None] * h
        local = np.einsum("qt,qtij,qtaj->tai", ev["vol_w"], stress, self.shape_gradients)
        # numpy's stub types bincount as intp, even with float weights.
        return np.bincount(self.dofs.ravel(), weights=local.ravel(),  # type: ignore[return-value]
                           minlength=self.n_dofs)

    def hessian_blocks(self, x: ArrayLike, pairs: Sequence[tuple[NDArray[np.int64], NDArray[np.int64]]],
                       upper: bool, projection: Projection = "none", reuse_buffer: bool = False
                       ) -> list[NDArray[np.float64]]:
        """``[(m, n_pairs, 3, 3)]`` N/m: the element Hessian blocks of ``pairs[0]``, exact.

        ``projection="project"`` is not offered for this element (the solver's τI shift is).
        """
        if projection != "none":
            raise InputError("fem.pd_strategy: 'project' is not available for the quadratic elements; use 'identity'")
        ev = self._evaluate(x)
        self._refuse_inverted(ev["bad"])
        h, pi = self._stress_terms(ev)
        a, b = pairs[0]
        m = self.mesh.n_tets
        # Tet axis last ("structure of arrays"), as in ElasticModel: long inner loops, and the
        # result is returned as a transposed view that SparsePattern.assemble reads without a copy.
        gradients = self._gradients_soa  # (Q, 10, 3, m)
        q_all = np.einsum("qtij,qajt->qait", h, gradients)  # q_a = H g_a, (Q, 10, 3, m)
        vol_w = ev["vol_w"]
        c1 = vol_w * self.mu
        c2 = vol_w * (self.mu - pi)
        c3 = vol_w * (pi if self.mean_dilatation else self.lam)
        out = np.zeros((len(a), 3, 3, m))
        scratch = np.empty((len(a), 3, 3, min(CHUNK, m)))
        for start in range(0, m, CHUNK):
            t = slice(start, min(start + CHUNK, m))
            block = out[..., t]
            temporary = scratch[..., : t.stop - t.start]
            for point in range(len(self.weights)):
                q = q_all[point][:, :, t]
                q_a, q_b = q[a], q[b]  # (P, 3, w)
                np.multiply(q_b[:, :, None, :], q_a[:, None, :, :], out=temporary)
                temporary *= c2[point, t]
                block += temporary
                np.multiply(q_a[:, :, None, :], q_b[:, None, :, :], out=temporary)
                temporary *= c3[point, t]
                block += temporary
                g = gradients[point][:, :, t]
                gg = np.einsum("pjt,pjt->pt", g[a], g[b]) * c1[point, t]
                for i in range(3):
                    block[:, i, i, :] += gg
            if self.mean_dilatation:
                # ∂J̄/∂x_a = Σ_q w_q J_q q_a, (10, 3, w)
                d = np.einsum("q,qt,qait->ait", self.weights, ev["j"][:, t], q_all[:, :, :, t])
                j_bar, log_j_bar = ev["j_bar"][t], ev["log_j_bar"][t]
                c4 = self.rest_volumes[t] * self.lam[t] * (1.0 - log_j_bar) / j_bar**2
                np.multiply(d[a][:, :, None, :], d[b][:, None, :, :], out=temporary)
                temporary *= c4
                block += temporary
        return [out.transpose(3, 0, 1, 2)]


def elastic_model(mesh: TetMesh, youngs_modulus: ArrayLike, poisson_ratio: ArrayLike, lame: str = "paper",
                  element: str = "nodal_pressure") -> ElasticModel | QuadraticModel:
    """The model of ``element`` (any of :data:`ELEMENTS` or :data:`QUADRATIC_ELEMENTS`) on ``mesh``."""
    if element in QUADRATIC_ELEMENTS:
        return QuadraticModel(mesh, youngs_modulus, poisson_ratio, lame, element)
    if element not in ELEMENTS:
        raise InputError(f"fem.element: {element!r} is not one of {', '.join(ELEMENTS + QUADRATIC_ELEMENTS)}")
    return ElasticModel(mesh, youngs_modulus, poisson_ratio, lame, element)
