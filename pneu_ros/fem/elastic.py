r"""Neo-Hookean elasticity on tetrahedra (paper Sec. 4.1, eq. 1), vectorized over tets.

Energy density, with :math:`C = F^T F` and :math:`J = \det F` (so :math:`\log\det C = 2\log J`):

.. math::
    \Psi = \frac{\mu}{2}\left(\operatorname{tr} C - \log\det C - 3\right) + \frac{\lambda}{8}\log^2\det C
         = \frac{\mu}{2}(\operatorname{tr} C - 3) - \mu \log J + \frac{\lambda}{2}\log^2 J.

Lamé parameters: :math:`\mu = E/(2(1+\nu))` and, by default, the paper's
:math:`\lambda = E/(3(1-2\nu))` (``lame="paper"``); ``lame="standard"`` gives
:math:`\lambda = E\nu/((1+\nu)(1-2\nu))`.

Two elements share every kernel (``element=``):

* ``"linear"`` (the paper's): :math:`E = \sum_t \Psi_t\,\operatorname{vol}(t)` with one F per tet.
  At ν near 0.5 it locks: one volume constraint per tet is more constraints than a tet mesh
  has dofs (about 5.5 tets per vertex against 3 dofs), so it predicts too little inflation.
* ``"nodal_pressure"`` (default) and ``"nodal_pressure_star"``: the average-nodal-pressure tet
  of Bonet & Burton (1998) in the energy form of a lumped P1 pressure field. The deviatoric
  part :math:`\frac\mu2(\operatorname{tr}C-3)-\mu\log J` stays per tet; the volumetric part
  :math:`\frac\lambda2\log^2 J` is replaced by one term per patch a of tets,

  .. math::
      U = \sum_a \frac{s_a^2}{2 c_a},\qquad s_a = \sum_{t \in a} w_{ta} \log J_t,\qquad
      c_a = \sum_{t \in a} \frac{w_{ta}}{\lambda_t},

  which is what eliminating a pressure field with a lumped mass matrix leaves (:math:`p_a =
  s_a/c_a` is the patch's pressure; across a material interface the compliances
  :math:`1/\lambda` add, so a stiff tet does not stiffen its soft neighbours' volume). With
  about one patch per vertex the mesh has far fewer volume constraints than dofs, so it does
  not lock. ``"nodal_pressure_star"`` takes every vertex's star as its patch (w = vol/4, the
  original); ``"nodal_pressure"`` gives each tet to one corner (a partition, w = vol), whose
  patches couple fewer vertices: about 1.2x the linear tet's solve time instead of 3-5x, for
  a somewhat larger error (docs/fem.md has both). A share ``stabilization`` (α, 2 %) of λ
  stays per tet: without it tets may change volume against their neighbours at no cost,
  which is unstable under hydrostatic tension above μ. With every tet its own patch and
  α = 0 the formulas give the linear element back.

First Piola stress, with :math:`H = F^{-T}`: :math:`P = \mu (F - H) + \pi\, H`, where
:math:`\pi = \lambda\log J` (linear) or :math:`\pi = \sum_a w_{ta} p_a / \operatorname{vol}(t)
+ \alpha\lambda\log J` (nodal pressure). Element quantities use shape-function gradients :math:`g_a`
(rows of :math:`D_m^{-1}`, :math:`g_0 = -\sum g_a`) so that :math:`F = \sum_a x_a g_a^T`. With
:math:`q_a = H g_a = \partial\log J/\partial x_a`, the 12x12 element Hessian is

.. math::
    K_{ai,bk} = \operatorname{vol}\,[\mu\,(g_a\cdot g_b)\,\delta_{ik} + (\mu - \pi)\, q_{bi} q_{ak}
               + \lambda\, q_{ai} q_{bk}],

where the nodal-pressure element keeps α of the last term and adds
:math:`\sum_a c_a^{-1} \nabla s_a \nabla s_a^T`: it couples every two vertices of a patch (for
star patches, the mesh's two-ring). Derivatives with respect
to each tet's E and ν (for the optimizer's implicit Jacobian) go through μ and λ, in which
the energy is linear (μ) or a closed form (λ): exact, not finite differences.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence
from typing import Literal, Protocol, Self

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..mesh.tetmesh import TetMesh, edge_matrices, tet_deformation_gradients
from .assembly import SparsePattern

Projection = Literal["none", "project"]
_ALL_PAIRS = (np.repeat(np.arange(4), 4), np.tile(np.arange(4), 4))
# Tets per chunk of the Hessian kernel: its temporaries (pairs x 9 x chunk doubles) stay in cache.
HESSIAN_CHUNK = 2048
LAME_OPTIONS = ("paper", "standard")
ELEMENTS = ("nodal_pressure", "nodal_pressure_star", "linear")
# Quadratic tets (pneu_ros.fem.quadratic): forward solves only, not the optimizer's loop.
QUADRATIC_ELEMENTS = ("quadratic_mean_dilatation", "quadratic")
# Share α of λ the nodal-pressure element keeps per tet (see the module docstring).
NODAL_STABILIZATION = 0.02


def lame_parameters(youngs_modulus: ArrayLike, poisson_ratio: ArrayLike, lame: str = "paper"
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(mu, lambda)`` in Pa from E (Pa) and ν; ``lame`` is ``"paper"`` (eq. 1) or ``"standard"``."""
    e = np.asarray(youngs_modulus, dtype=np.float64)
    nu = np.asarray(poisson_ratio, dtype=np.float64)
    mu = e / (2.0 * (1.0 + nu))
    if lame == "paper":
        lam = e / (3.0 * (1.0 - 2.0 * nu))
    elif lame == "standard":
        lam = e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    else:
        raise InputError(f"lame: {lame!r} is not one of {', '.join(LAME_OPTIONS)}")
    return mu, lam


def lame_poisson_derivatives(poisson_ratio: ArrayLike, lame: str = "paper"
                             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(dμ/dν, dλ/dν)`` per unit E (Pa per Pa) at ν, for :func:`lame_parameters`."""
    nu = np.asarray(poisson_ratio, dtype=np.float64)
    d_mu = -0.5 / (1.0 + nu) ** 2
    if lame == "paper":
        d_lam = 2.0 / (3.0 * (1.0 - 2.0 * nu) ** 2)
    elif lame == "standard":
        d_lam = (1.0 + 2.0 * nu**2) / ((1.0 + nu) * (1.0 - 2.0 * nu)) ** 2
    else:
        raise InputError(f"lame: {lame!r} is not one of {', '.join(LAME_OPTIONS)}")
    return d_mu, d_lam


def per_tet_material(youngs_modulus: ArrayLike, poisson_ratio: ArrayLike, n_tets: int
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(E (m,) Pa, ν (m,))`` from scalars or per-tet arrays; InputError unless E > 0 and ν in (-1, 0.5)."""
    e = np.broadcast_to(np.asarray(youngs_modulus, dtype=np.float64), (n_tets,)).copy()
    if not np.all(np.isfinite(e)) or not np.all(e > 0):
        raise InputError(f"youngs_modulus: must be finite and > 0 Pa, got minimum {e.min()}")
    nu = np.broadcast_to(np.asarray(poisson_ratio, dtype=np.float64), (n_tets,)).copy()
    if not np.all((nu > -1.0) & (nu < 0.5)):
        raise InputError(f"poisson_ratio: must lie in (-1, 0.5), got range [{nu.min()}, {nu.max()}]")
    return e, nu


def _det3(f: NDArray[np.float64]) -> NDArray[np.float64]:
    return (f[:, 0, 0] * (f[:, 1, 1] * f[:, 2, 2] - f[:, 1, 2] * f[:, 2, 1])
            - f[:, 0, 1] * (f[:, 1, 0] * f[:, 2, 2] - f[:, 1, 2] * f[:, 2, 0])
            + f[:, 0, 2] * (f[:, 1, 0] * f[:, 2, 1] - f[:, 1, 1] * f[:, 2, 0]))


def _cofactor(f: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cofactor matrices ``(m, 3, 3)``: ``cof F = det(F) F^{-T}``, defined for any F."""
    c = np.empty_like(f)
    c[:, 0, 0] = f[:, 1, 1] * f[:, 2, 2] - f[:, 1, 2] * f[:, 2, 1]
    c[:, 0, 1] = f[:, 1, 2] * f[:, 2, 0] - f[:, 1, 0] * f[:, 2, 2]
    c[:, 0, 2] = f[:, 1, 0] * f[:, 2, 1] - f[:, 1, 1] * f[:, 2, 0]
    c[:, 1, 0] = f[:, 0, 2] * f[:, 2, 1] - f[:, 0, 1] * f[:, 2, 2]
    c[:, 1, 1] = f[:, 0, 0] * f[:, 2, 2] - f[:, 0, 2] * f[:, 2, 0]
    c[:, 1, 2] = f[:, 0, 1] * f[:, 2, 0] - f[:, 0, 0] * f[:, 2, 1]
    c[:, 2, 0] = f[:, 0, 1] * f[:, 1, 2] - f[:, 0, 2] * f[:, 1, 1]
    c[:, 2, 1] = f[:, 0, 2] * f[:, 1, 0] - f[:, 0, 0] * f[:, 1, 2]
    c[:, 2, 2] = f[:, 0, 0] * f[:, 1, 1] - f[:, 0, 1] * f[:, 1, 0]
    return c




def _partition_tets(tets: NDArray[np.int64], n_vertices: int, rest_volumes: NDArray[np.float64]) -> NDArray[np.int64]:
    """Owner vertex of each tet: tets in mesh order join the corner whose patch holds the least
    volume so far (ties: the lowest vertex), which gives compact patches of similar size."""
    owned = np.zeros(n_vertices)
    owner = np.empty(len(tets), dtype=np.int64)
    for e, corners in enumerate(tets.tolist()):
        best = min(corners, key=lambda v: (owned[v], v))
        owner[e] = best
        owned[best] += rest_volumes[e]
    return owner


class NodalCoupling:
    """Index structures of the nodal-pressure element for one tet mesh, built once and shared.

    A patch is a set of tets sharing one volume term. ``patches="vertex"`` (Bonet & Burton) has
    one patch per vertex, its star, each tet in four patches with weight vol/4;
    ``patches="partition"`` gives each tet to one of its corners (the one whose patch is
    smallest so far), so patches do not overlap and each couples fewer vertices.

    Attributes:
        member_tet, member_patch, member_weight: ``(M,)`` each tet-in-patch membership and
            its weight w (m^3).
        n_patches: number of patches (one per vertex; a vertex may own none).
        ring_a, ring_b: ``(R,) int64`` the (patch, vertex) pairs where a patch's tets touch a
            vertex, sorted by patch then vertex.
        ring_of_member: ``(M, 4) int64`` ring entry of each membership's four corners.
        ring_ptr: ``(n_patches+1,)`` start of each patch's ring entries.
    """

    def __init__(self, tets: NDArray[np.int64], n_vertices: int, rest_volumes: NDArray[np.float64],
                 patches: str = "vertex") -> None:
        n = int(n_vertices)
        m = len(tets)
        self.n_vertices = n
        self.n_patches = n
        self.tets = tets
        if patches == "vertex":
            self.member_tet = np.repeat(np.arange(m), 4)
            self.member_patch = tets.ravel().copy()
            self.member_weight = np.repeat(rest_volumes / 4.0, 4)
        elif patches == "partition":
            self.member_tet = np.arange(m)
            self.member_patch = _partition_tets(tets, n, rest_volumes)
            self.member_weight = rest_volumes.copy()
        else:
            raise InputError(f"nodal patches: {patches!r} is not one of vertex, partition")
        self.patches = patches
        corners = tets[self.member_tet]  # (M, 4)
        keys = self.member_patch[:, None] * n + corners
        ring_keys, inverse = np.unique(keys, return_inverse=True)
        self.ring_of_member = inverse.reshape(len(self.member_tet), 4)
        self.ring_a = ring_keys // n
        self.ring_b = ring_keys % n
        self.ring_ptr = np.concatenate([[0], np.cumsum(np.bincount(self.ring_a, minlength=self.n_patches))])
        self._stars: dict[bool, tuple[NDArray[np.int64], ...]] = {}

    def star_pairs(self, upper: bool) -> tuple[NDArray[np.int64], ...]:
        """``(node_pairs (P, 2), first (T,), second (T,), patch (T,), pair (T,))``.

        Every two ring entries (a, b), (a, c) of one patch a give a star entry: its Hessian
        block (b, c) gets ``u_ab u_ac^T / c_a``. ``node_pairs`` are the distinct (b, c), with
        b <= c when ``upper``; ``pair`` maps each star entry to its row of ``node_pairs``.
        """
        if upper not in self._stars:
            n = self.n_vertices
            length = np.diff(self.ring_ptr)
            count = length**2
            patch = np.repeat(np.arange(self.n_patches), count)
            local = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
            row_length = length[patch]
            i, j = local // row_length, local % row_length
            if upper:
                keep = i <= j  # ring entries are sorted by b, so this is b <= c
                patch, i, j = patch[keep], i[keep], j[keep]
            first = self.ring_ptr[patch] + i
            second = self.ring_ptr[patch] + j
            keys = self.ring_b[first] * n + self.ring_b[second]
            pair_keys, pair = np.unique(keys, return_inverse=True)
            node_pairs = np.stack([pair_keys // n, pair_keys % n], axis=1)
            self._stars[upper] = (node_pairs, first, second, patch, pair.ravel())
        return self._stars[upper]


@dataclasses.dataclass
class _Evaluation:
    """One pass of the kernel at some positions (internal)."""

    f: NDArray[np.float64]
    log_j: NDArray[np.float64]
    bad: NDArray[np.bool_]
    energy: NDArray[np.float64]
    h: NDArray[np.float64] | None = None
    volumetric: NDArray[np.float64] | None = None  # π per tet, Pa
    nodal_pressure: NDArray[np.float64] | None = None  # p_a, Pa (nodal element)
    compliance: NDArray[np.float64] | None = None  # c_a, m^3/Pa (nodal element)


class ModelNodes(Protocol):
    """What :class:`TetModelBase` reads of a model's mesh: a :class:`TetMesh`, or the P2 nodes of a
    :class:`~pneu_ros.fem.quadratic.QuadraticTetMesh`."""

    @property
    def vertices(self) -> NDArray[np.float64]: ...
    @property
    def n_vertices(self) -> int: ...


class TetModelBase:
    """What every tet model shares: positions, dofs, the sparse pattern, material copies, the Hessian.

    Subclasses set ``mesh`` (with ``vertices``, ``n_vertices``) and ``_pattern = None``, and define
    ``_set_material``, ``coupling_sets`` and ``hessian_blocks``.
    """

    mesh: ModelNodes
    poisson_ratio: NDArray[np.float64]
    _pattern: SparsePattern | None

    def _set_material(self, youngs_modulus: ArrayLike, poisson_ratio: ArrayLike) -> None:
        raise NotImplementedError

    def coupling_sets(self, upper: bool
                      ) -> tuple[list[NDArray[np.int64]], list[tuple[NDArray[np.int64], NDArray[np.int64]] | None]]:
        raise NotImplementedError

    def hessian_blocks(self, x: ArrayLike, pairs: Sequence[tuple[NDArray[np.int64], NDArray[np.int64]]],
                       upper: bool, projection: Projection = "none", reuse_buffer: bool = False
                       ) -> list[NDArray[np.float64]]:
        raise NotImplementedError

    def with_youngs_modulus(self, youngs_modulus: ArrayLike) -> Self:
        """A copy with new E (Pa, scalar or (m,)) sharing the geometry and sparse pattern."""
        return self.with_material(youngs_modulus, self.poisson_ratio)

    def with_material(self, youngs_modulus: ArrayLike, poisson_ratio: ArrayLike) -> Self:
        """A copy with new E (Pa) and ν (each scalar or (m,)) sharing the geometry and pattern."""
        other = copy.copy(self)
        other._set_material(youngs_modulus, poisson_ratio)
        return other

    @property
    def rest_vertices(self) -> NDArray[np.float64]:
        return self.mesh.vertices

    @property
    def n_dofs(self) -> int:
        return 3 * self.mesh.n_vertices

    @property
    def pattern(self) -> SparsePattern:
        """The full Hessian's sparse pattern, built on first use and shared by copies."""
        if self._pattern is None:
            sets, pairs = self.coupling_sets(upper=False)
            self._pattern = SparsePattern(self.mesh.n_vertices, sets, pairs=pairs)
        return self._pattern

    def _positions(self, x: ArrayLike) -> NDArray[np.float64]:
        x = np.asarray(x, dtype=np.float64)
        if x.size != self.n_dofs:
            raise InputError(f"positions: expected {self.mesh.n_vertices} x 3 values, got shape {x.shape}")
        return x.reshape(-1, 3)

    def hessian(self, x: ArrayLike, projection: Projection = "none") -> sp.csr_matrix:
        """∂²E_elas/∂x² as ``(3n, 3n)`` CSR, N/m, over the shared pattern."""
        blocks = self.hessian_blocks(x, self.pattern.pairs, False, projection, reuse_buffer=True)
        return self.pattern.matrix(self.pattern.assemble(blocks))


class ElasticModel(TetModelBase):
    """Neo-Hookean tet mesh with per-tet E and ν: energy, gradient, Hessian and material derivatives.

    Args:
        mesh: rest shape (its vertices are the reference configuration X).
        youngs_modulus: E, Pa, scalar or ``(m,)``; must be > 0.
        poisson_ratio: ν, scalar or ``(m,)``, in (-1, 0.5).
        lame: ``"paper"`` (λ = E/(3(1-2ν)), eq. 1) or ``"standard"``.
        element: ``"nodal_pressure"`` (locking-free, partition patches, default),
            ``"nodal_pressure_star"`` (star patches) or ``"linear"`` (the paper's).
        stabilization: share α of λ the nodal-pressure elements keep per tet, in [0, 1).

    Positions ``x`` are accepted as ``(n, 3)`` or ``(3n,)``, in m. Gradients are ``(3n,)``
    in N (J/m) with dof order ``3*vertex + axis``; Hessians are ``(3n, 3n)`` CSR in N/m.
    """

    mesh: TetMesh

    def __init__(self, mesh: TetMesh, youngs_modulus: ArrayLike, poisson_ratio: ArrayLike = 0.49,
                 lame: str = "paper", element: str = "nodal_pressure",
                 stabilization: float = NODAL_STABILIZATION) -> None:
        if element in QUADRATIC_ELEMENTS:
            raise InputError(f"fem.element: {element!r} is for single forward solves (pneu simulate, the "
                             f"fabrication check); this stage needs one of {', '.join(ELEMENTS)}")
        if element not in ELEMENTS:
            raise InputError(f"fem.element: {element!r} is not one of {', '.join(ELEMENTS)}")
        self.mesh = mesh
        self.lame = lame
        self.element = element
        if not 0.0 <= stabilization < 1.0:
            raise InputError(f"stabilization: must lie in [0, 1), got {stabilization}")
        self.stabilization = stabilization if element != "linear" else 0.0
        m = mesh.n_tets
        dm = edge_matrices(mesh.vertices, mesh.tets)
        self.rest_volumes = _det3(dm) / 6.0
        if np.any(self.rest_volumes <= 0):
            raise InputError(f"tet mesh: {int(np.sum(self.rest_volumes <= 0))} tets have non-positive rest volume")
        dm_inv = np.linalg.inv(dm)
        self._rest_inverse = dm_inv
        self.shape_gradients = np.concatenate([-dm_inv.sum(axis=1, keepdims=True), dm_inv], axis=1)  # (m, 4, 3)
        self.dofs = (3 * mesh.tets[:, :, None] + np.arange(3)).reshape(m, 12)
        self._gg = np.einsum("taj,tbj->tab", self.shape_gradients, self.shape_gradients)
        self._gg_soa = np.ascontiguousarray(self._gg.transpose(1, 2, 0))  # (4, 4, m)
        self._pattern: SparsePattern | None = None
        self._buffers: dict[tuple[int, ...], NDArray[np.float64]] = {}
        patches = "vertex" if element == "nodal_pressure_star" else "partition"
        self.coupling = (None if element == "linear"
                         else NodalCoupling(mesh.tets, mesh.n_vertices, self.rest_volumes, patches))
        self._set_material(youngs_modulus, poisson_ratio)

    # --- material -------------------------------------------------------------------------
    def _set_material(self, youngs_modulus: ArrayLike, poisson_ratio: ArrayLike) -> None:
        e, nu = per_tet_material(youngs_modulus, poisson_ratio, self.mesh.n_tets)
        mu_per_e, lambda_per_e = lame_parameters(1.0, nu, self.lame)
        if self.coupling is not None and not np.all(lambda_per_e > 0):
            raise InputError("poisson_ratio: the nodal-pressure element needs lambda > 0 "
                             f"(lame {self.lame!r} gives lambda <= 0 at nu = {nu.min():g})")
        self.youngs_modulus = e
        self.poisson_ratio = nu
        self.mu = e * mu_per_e
        self.lam = e * lambda_per_e
        # The nodal-pressure element splits λ: (1 - α) per vertex, α per tet (see the module doc).
        self._lam_nodal = (1.0 - self.stabilization) * self.lam
        self._lam_element = self.stabilization * self.lam if self.coupling is not None else self.lam

    def restricted_to(self, keep: NDArray[np.bool_]) -> ElasticModel:
        """The model of the tets ``keep (m,) bool`` only (same vertices, material and element)."""
        mesh = TetMesh(self.mesh.vertices, self.mesh.tets[keep], self.mesh.region[keep])
        return ElasticModel(mesh, self.youngs_modulus[keep], self.poisson_ratio[keep], self.lame, self.element,
                            self.stabilization)

    def coupling_sets(self, upper: bool
                      ) -> tuple[list[NDArray[np.int64]], list[tuple[NDArray[np.int64], NDArray[np.int64]] | None]]:
        """Element sets and explicit local pairs of the Hessian's pattern (see :class:`SparsePattern`).

        The tets, and for the nodal-pressure elements the vertex pairs of every patch (one
        block each; b <= c when ``upper``). :meth:`hessian_blocks` fills them in this order.
        """
        if self.coupling is None:
            return [self.mesh.tets], [None]
        node_pairs = self.coupling.star_pairs(upper)[0]
        return [self.mesh.tets, node_pairs], [None, (np.array([0]), np.array([1]))]

    # --- kinematics -----------------------------------------------------------------------
    @property
    def rest_inverse(self) -> NDArray[np.float64]:
        """``D_m^{-1} (m, 3, 3)`` 1/m, the inverse rest edge matrix of every tet (F = D_s D_m^{-1})."""
        return np.asarray(self._rest_inverse, dtype=np.float64)

    def deformation_gradients(self, x: ArrayLike) -> NDArray[np.float64]:
        """``F (m, 3, 3)`` of every tet at positions ``x``."""
        return tet_deformation_gradients(self.mesh.vertices, self._positions(x), self.mesh.tets, self._rest_inverse)

    def det_f(self, x: ArrayLike) -> NDArray[np.float64]:
        """``det F (m,)``; ≤ 0 means an inverted tet."""
        return _det3(self.deformation_gradients(x))

    # --- kernels ----------------------------------------------------------------------------
    def _evaluate(self, x: ArrayLike, want_derivatives: bool) -> _Evaluation:
        f = self.deformation_gradients(x)
        j = _det3(f)
        bad = ~(j > 0)
        vol = self.rest_volumes
        log_j = np.log(np.where(bad, 1.0, j))
        deviatoric = vol * (0.5 * self.mu * (np.einsum("tij,tij->t", f, f) - 3.0) - self.mu * log_j)
        result = _Evaluation(f=f, log_j=log_j, bad=bad, energy=deviatoric)
        if self.coupling is None:
            result.energy = deviatoric + vol * 0.5 * self.lam * log_j**2
            result.volumetric = self.lam * log_j
        else:
            coupling = self.coupling
            m = self.mesh.n_tets
            tet, patch, w = coupling.member_tet, coupling.member_patch, coupling.member_weight
            s = np.bincount(patch, weights=w * log_j[tet], minlength=coupling.n_patches)
            c = np.bincount(patch, weights=w / self._lam_nodal[tet], minlength=coupling.n_patches)
            c_safe = np.where(c > 0, c, 1.0)
            p = s / c_safe
            # Each patch's s²/2c is shared among its tets by their compliance w/λ.
            share = np.bincount(tet, weights=0.5 * p[patch] ** 2 * w / self._lam_nodal[tet], minlength=m)
            result.energy = deviatoric + share + vol * 0.5 * self._lam_element * log_j**2
            result.volumetric = np.bincount(tet, weights=w * p[patch], minlength=m) / vol + self._lam_element * log_j
            result.nodal_pressure = p
            result.compliance = c_safe
        result.energy[bad] = np.inf
        if want_derivatives:
            result.h = _cofactor(f) / np.where(bad, 1.0, j)[:, None, None]  # F^{-T}
        return result

    def _local_gradient(self, ev: _Evaluation) -> NDArray[np.float64]:
        assert ev.h is not None and ev.volumetric is not None
        stress = self.mu[:, None, None] * (ev.f - ev.h) + ev.volumetric[:, None, None] * ev.h
        return self.rest_volumes[:, None, None] * np.matmul(self.shape_gradients, stress.transpose(0, 2, 1))

    def _log_j_gradients(self, ev: _Evaluation) -> NDArray[np.float64]:
        """``q (m, 4, 3)``: ∂ log J_t / ∂x_a = F^{-T} g_a."""
        assert ev.h is not None
        return np.matmul(self.shape_gradients, ev.h.transpose(0, 2, 1))

    def _element_blocks(self, ev: _Evaluation, projection: Projection,
                        pairs: tuple[NDArray[np.int64], NDArray[np.int64]], reuse_buffer: bool) -> NDArray[np.float64]:
        """The per-tet part of the Hessian as ``(m, n_pairs, 3, 3)`` blocks."""
        assert ev.h is not None and ev.volumetric is not None
        vol = self.rest_volumes
        lam = self._lam_element
        cross = self.mu - ev.volumetric
        if projection == "project":
            return self._projected_hessian(ev.f, ev.h, self.mu, lam, cross)[:, pairs[0], pairs[1]]
        return self._exact_hessian(ev.h, vol * self.mu, vol * lam, vol * cross, pairs, reuse_buffer)

    def _star_blocks(self, ev: _Evaluation, upper: bool) -> NDArray[np.float64]:
        """The nodal-pressure coupling ``Σ_a ∇s_a ∇s_a^T / c_a`` as one block per star vertex pair."""
        assert self.coupling is not None and ev.compliance is not None
        node_pairs, first, second, patch, pair = self.coupling.star_pairs(upper)
        u = self._ring_vectors(ev)
        scale = 1.0 / ev.compliance[patch]
        u1 = u[first] * scale[:, None]
        u2 = u[second]
        out = np.empty((len(node_pairs), 1, 3, 3))
        for i in range(3):
            for k in range(3):
                out[:, 0, i, k] = np.bincount(pair, weights=u1[:, i] * u2[:, k], minlength=len(node_pairs))
        return out

    def _ring_vectors(self, ev: _Evaluation) -> NDArray[np.float64]:
        """``u (R, 3)`` m^2: u_ab = ∂s_a/∂x_b = Σ_{t ∋ a, b} w_t ∂ log J_t/∂x_b, per ring entry (a, b)."""
        assert self.coupling is not None
        q = self._log_j_gradients(ev)
        coupling = self.coupling
        weighted = coupling.member_weight[:, None, None] * q[coupling.member_tet]  # (M, 4, 3)
        ring = coupling.ring_of_member.ravel()
        n_ring = len(coupling.ring_a)
        return np.stack([np.bincount(ring, weights=weighted[:, :, i].ravel(), minlength=n_ring)
                         for i in range(3)], axis=1)

    def _exact_hessian(self, h: NDArray[np.float64], vol_mu: NDArray[np.float64], vol_lambda: NDArray[np.float64],
                       vol_c: NDArray[np.float64], pairs: tuple[NDArray[np.int64], NDArray[np.int64]],
                       reuse_buffer: bool = False) -> NDArray[np.float64]:
        """``(m, n_pairs, 3, 3)`` [t, p, i, k] = vol (λ q_ai q_bk + c q_bi q_ak + μ g_a·g_b δ_ik), (a, b) = pairs[p].

        Computed tet-axis-last (long inner loops) in chunks of tets that keep the temporaries
        in cache, and returned as a transposed view of that array, which
        :meth:`SparsePattern.assemble` reads without a copy. With ``reuse_buffer`` the result
        lives in a buffer owned by the model and is overwritten by the next such call
        (for callers that assemble it at once).
        """
        a, b = pairs
        n_pairs, m = len(a), len(h)
        q = np.ascontiguousarray(np.matmul(self.shape_gradients, h.transpose(0, 2, 1)).transpose(1, 2, 0))  # (4, 3, m)
        q_lambda = q * vol_lambda
        q_c = q * vol_c
        gg_mu = self._gg_soa[a, b] * vol_mu  # (n_pairs, m)
        shape = (n_pairs, 3, 3, m)
        if reuse_buffer:
            out = self._buffers.get(shape)
            if out is None:
                out = self._buffers[shape] = np.empty(shape)
        else:
            out = np.empty(shape)
        scratch = np.empty((n_pairs, 3, 3, min(HESSIAN_CHUNK, m)))
        with_lambda = bool(np.any(vol_lambda))
        for start in range(0, m, HESSIAN_CHUNK):
            chunk = slice(start, min(start + HESSIAN_CHUNK, m))
            width = chunk.stop - chunk.start
            block = out[..., chunk]
            temporary = scratch[..., :width]
            q_chunk = q[:, :, chunk]
            np.multiply(q_c[:, :, chunk][b][:, :, None, :], q_chunk[a][:, None, :, :], out=block)
            if with_lambda:
                np.multiply(q_lambda[:, :, chunk][a][:, :, None, :], q_chunk[b][:, None, :, :], out=temporary)
                block += temporary
            for i in range(3):
                block[:, i, i, :] += gg_mu[:, chunk]
        return out.transpose(3, 0, 1, 2)

    def _projected_hessian(self, f: NDArray[np.float64], h: NDArray[np.float64], mu: NDArray[np.float64],
                           lam: NDArray[np.float64], cross: NDArray[np.float64]) -> NDArray[np.float64]:
        """Element Hessians with dP/dF projected onto its positive semidefinite part."""
        m = len(f)
        eye = np.eye(3)
        # dP_ij/dF_kl = mu d_ik d_jl + (mu - pi) H_il H_kj + lam H_ij H_kl
        tangent = (mu[:, None, None, None, None] * eye[None, :, None, :, None] * eye[None, None, :, None, :]
                   + cross[:, None, None, None, None] * np.einsum("til,tkj->tijkl", h, h)
                   + lam[:, None, None, None, None] * np.einsum("tij,tkl->tijkl", h, h)).reshape(m, 9, 9)
        tangent = 0.5 * (tangent + tangent.transpose(0, 2, 1))
        values, vectors = np.linalg.eigh(tangent)
        values = np.maximum(values, 0.0)
        tangent = np.einsum("tpr,tr,tqr->tpq", vectors, values, vectors).reshape(m, 3, 3, 3, 3)
        g = self.shape_gradients
        half = np.einsum("tijkl,taj->taikl", tangent, g)
        return self.rest_volumes[:, None, None, None, None] * np.einsum("taikl,tbl->tabik", half, g)

    def _scatter_gradient(self, local_gradient: NDArray[np.float64]) -> NDArray[np.float64]:
        # numpy's stub types bincount as intp, even with float weights.
        return np.bincount(self.dofs.ravel(), weights=local_gradient.ravel(),  # type: ignore[return-value]
                           minlength=self.n_dofs)

    # --- public API -------------------------------------------------------------------------
    def energy(self, x: ArrayLike) -> float:
        """E_elas (J); +inf if any tet is inverted or flat."""
        ev = self._evaluate(x, False)
        return float("inf") if ev.bad.any() else float(ev.energy.sum())

    def energy_per_tet(self, x: ArrayLike) -> NDArray[np.float64]:
        """``(m,)`` J, each tet's share of E_elas (+inf for inverted tets); they sum to E_elas.

        For the nodal-pressure element a vertex's volumetric term is shared among its tets
        in proportion to their compliance vol/λ.
        """
        return self._evaluate(x, False).energy

    def cauchy_stress(self, x: ArrayLike) -> NDArray[np.float64]:
        """``σ (m, 3, 3)`` Pa, each tet's Cauchy (true) stress at positions ``x``.

        σ = P Fᵀ / J = (μ (F Fᵀ - I) + π I) / J with the element's volumetric stress π (for the
        nodal-pressure element the patch pressure the solve uses, not the locked per-tet one).
        Raises InputError on inverted tets.
        """
        ev = self._evaluate(x, False)
        self._refuse_inverted(ev.bad)
        assert ev.volumetric is not None
        left = np.matmul(ev.f, ev.f.transpose(0, 2, 1)) - np.eye(3)
        stress = self.mu[:, None, None] * left + ev.volumetric[:, None, None] * np.eye(3)
        return stress / np.exp(ev.log_j)[:, None, None]

    def gradient(self, x: ArrayLike) -> NDArray[np.float64]:
        """∂E_elas/∂x ``(3n,)`` N. Raises InputError on inverted tets."""
        ev = self._evaluate(x, True)
        self._refuse_inverted(ev.bad)
        return self._scatter_gradient(self._local_gradient(ev))

    def hessian_blocks(self, x: ArrayLike, pairs: Sequence[tuple[NDArray[np.int64], NDArray[np.int64]]],
                       upper: bool, projection: Projection = "none", reuse_buffer: bool = False
                       ) -> list[NDArray[np.float64]]:
        """Local blocks of ∂²E_elas/∂x² for the sets of :meth:`coupling_sets` ``(upper)``.

        ``pairs[0]`` are the tet pairs to fill (``(m, len(pairs[0]), 3, 3)`` N/m); the
        nodal-pressure element adds one ``(P, 1, 3, 3)`` block per star vertex pair. With
        ``projection="project"`` each tet's dP/dF is clamped at zero eigenvalues (the star
        coupling is positive semidefinite already). ``reuse_buffer=True`` returns the tet
        blocks in a model-owned buffer that the next such call overwrites.
        """
        ev = self._evaluate(x, True)
        self._refuse_inverted(ev.bad)
        return self._blocks(ev, pairs, upper, projection, reuse_buffer)

    def _blocks(self, ev: _Evaluation, pairs: Sequence[tuple[NDArray[np.int64], NDArray[np.int64]]], upper: bool,
                projection: Projection, reuse_buffer: bool) -> list[NDArray[np.float64]]:
        blocks = [self._element_blocks(ev, projection, pairs[0], reuse_buffer)]
        if self.coupling is not None:
            blocks.append(self._star_blocks(ev, upper))
        return blocks

    def energy_gradient_hessian(self, x: ArrayLike, projection: Projection = "none"
                                ) -> tuple[float, NDArray[np.float64], sp.csr_matrix]:
        """``(E_elas, gradient (3n,), Hessian CSR)``."""
        ev = self._evaluate(x, True)
        self._refuse_inverted(ev.bad)
        pattern = self.pattern
        hessian = pattern.matrix(pattern.assemble(self._blocks(ev, pattern.pairs, False, projection, True)))
        return float(ev.energy.sum()), self._scatter_gradient(self._local_gradient(ev)), hessian

    def material_derivatives(self, x: ArrayLike, d_modulus: sp.spmatrix | None,
                             d_poisson: sp.spmatrix | None = None
                             ) -> tuple[sp.csc_matrix, NDArray[np.float64]]:
        """Derivatives of the force and the energy with respect to G material parameters.

        Args:
            x: positions, m.
            d_modulus: ``(m, G)`` sparse, Pa: dE_t/dθ_g of each tet's Young's modulus (None: 0).
            d_poisson: ``(m, G)`` sparse: dν_t/dθ_g (None: ν does not depend on θ).

        Returns:
            ``(∂²E_elas/∂x∂θ (3n, G) CSC in N, ∂E_elas/∂θ (G,) in J)``, exact.
        """
        ev = self._evaluate(x, True)
        self._refuse_inverted(ev.bad)
        m = self.mesh.n_tets
        columns = (d_modulus if d_modulus is not None else d_poisson)
        if columns is None:
            raise InputError("material_derivatives: give d_modulus, d_poisson or both")
        n_columns = columns.shape[1]
        zero = sp.csc_matrix((m, n_columns))
        d_e = sp.csc_matrix(d_modulus) if d_modulus is not None else zero
        d_nu = sp.csc_matrix(d_poisson) if d_poisson is not None else zero
        if d_e.shape != (m, n_columns) or d_nu.shape != (m, n_columns):
            raise InputError(f"material_derivatives: expected ({m}, G) matrices, got {d_e.shape} and {d_nu.shape}")
        mu_per_e, lambda_per_e = lame_parameters(1.0, self.poisson_ratio, self.lame)
        dmu_dnu, dlambda_dnu = lame_poisson_derivatives(self.poisson_ratio, self.lame)
        e = self.youngs_modulus
        d_mu = (sp.diags(mu_per_e) @ d_e + sp.diags(e * dmu_dnu) @ d_nu).tocsc()
        d_lambda = (sp.diags(lambda_per_e) @ d_e + sp.diags(e * dlambda_dnu) @ d_nu).tocsc()
        vol = self.rest_volumes
        f, h, log_j = ev.f, ev.h, ev.log_j
        assert h is not None
        g = self.shape_gradients
        # μ: linear in each tet's μ; per unit μ the energy density is ½(tr C - 3) - log J.
        q = self._log_j_gradients(ev)  # (m, 4, 3): H g_a
        energy_mu = vol * (0.5 * (np.einsum("tij,tij->t", f, f) - 3.0) - log_j)
        force_mu = self._per_tet_columns(vol[:, None, None] * np.matmul(g, (f - h).transpose(0, 2, 1)))
        force = force_mu @ d_mu
        energy = energy_mu @ d_mu
        if self.coupling is None:
            energy_lambda = vol * 0.5 * log_j**2
            force = force + self._per_tet_columns((vol * log_j)[:, None, None] * q) @ d_lambda
        else:
            alpha = self.stabilization
            # ∂c_a/∂λ_t = -w_t/λ_t² for each corner a, so ∂(s²/2c)/∂λ_t = p_a² w_t / (2 λ_t²) and
            # ∂p_a/∂λ_t = p_a w_t / (c_a λ_t²); the force Σ_a p_a ∇s_a changes along ∇s_a.
            assert ev.nodal_pressure is not None and ev.compliance is not None
            p, c = ev.nodal_pressure, ev.compliance
            coupling = self.coupling
            tet, patch, w = coupling.member_tet, coupling.member_patch, coupling.member_weight
            lam_nodal = self._lam_nodal
            energy_lambda = ((1.0 - alpha) * np.bincount(tet, weights=0.5 * p[patch] ** 2 * w / lam_nodal[tet] ** 2,
                                                         minlength=m)
                             + alpha * vol * 0.5 * log_j**2)
            incidence = sp.csr_matrix(((1.0 - alpha) * w / lam_nodal[tet] ** 2, (patch, tet)),
                                      shape=(coupling.n_patches, m))
            per_vertex = sp.diags(p / c) @ incidence @ d_lambda  # (n, G)
            force = force + self._star_gradients(ev) @ per_vertex
            if alpha:
                force = force + self._per_tet_columns(
                    (alpha * vol * log_j)[:, None, None] * q) @ d_lambda
        energy = energy + energy_lambda @ d_lambda
        return sp.csc_matrix(force), np.asarray(energy).ravel()

    def _per_tet_columns(self, local: NDArray[np.float64]) -> sp.csc_matrix:
        """``(3n, m)`` CSC whose column t holds tet t's local vector ``local[t] (4, 3)``."""
        m = self.mesh.n_tets
        order = np.argsort(self.dofs, axis=1)
        rows = np.take_along_axis(self.dofs, order, axis=1)
        data = np.take_along_axis(local.reshape(m, 12), order, axis=1)
        return sp.csc_matrix((data.ravel(), rows.ravel(), np.arange(0, 12 * m + 1, 12)), shape=(self.n_dofs, m))

    def _star_gradients(self, ev: _Evaluation) -> sp.csc_matrix:
        """``(3n, patches)`` CSC, m^2: column a is ∇s_a (nonzero on the vertices of patch a's tets)."""
        assert self.coupling is not None
        u = self._ring_vectors(ev)
        coupling = self.coupling
        rows = (3 * coupling.ring_b[:, None] + np.arange(3)).ravel()
        indptr = 3 * coupling.ring_ptr
        return sp.csc_matrix((u.ravel(), rows, indptr), shape=(self.n_dofs, coupling.n_patches))

    def _refuse_inverted(self, bad: NDArray[np.bool_]) -> None:
        if bad.any():
            raise InputError(f"positions: {int(bad.sum())} tets are inverted or flat (det F <= 0)")
