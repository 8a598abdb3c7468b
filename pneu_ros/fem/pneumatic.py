r"""Chamber volumes from boundary triangles, with analytic gradient and Hessian.

:math:`V(x) = s\,\frac16 \sum_f x_a \cdot (x_b \times x_c)` over the chamber's triangles
:math:`(a, b, c)`, with :math:`s = \pm 1` the sign that makes :math:`V \ge 0` at ``x``: the
result does not depend on whether the triangles point into or out of the cavity, as long as
they are consistently oriented. Gradient: :math:`\partial V/\partial x_a = \frac s6 x_b \times x_c`
(cyclically). Hessian blocks: :math:`\partial^2 V/\partial x_a \partial x_b = -\frac s6 [x_c]_\times`,
:math:`\partial^2 V/\partial x_a \partial x_c = \frac s6 [x_b]_\times`, zero on the diagonal.

Chambers of quadratic tets (:mod:`pneu_ros.fem.quadratic`) have 6-node triangles (corners,
then the nodes of edges 01, 12, 20) that curve as they deform. Their volume
:math:`V = \frac s3 \sum_f \int x\cdot(x_{,s}\times x_{,t})\,ds\,dt` is a cubic polynomial
in the node positions; a 6-point rule of degree 4 integrates it exactly, and its gradient and
Hessian follow from the trilinear form :math:`u\cdot(v\times w)` at each point.

Pressure work uses gauge pressure: the rest shape is in equilibrium at atmosphere, so the
paper's :math:`p_0 V_0` term and the atmospheric part of each :math:`p_i` cancel and
:math:`E_\text{sys} = E_\text{elas} - \sum_i p_i V_i` with :math:`p_i` relative to the atmosphere.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError


def _faces(faces: ArrayLike, n_vertices: int) -> NDArray[np.int64]:
    f = np.asarray(faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] not in (3, 6) or len(f) == 0:
        raise InputError(f"chamber faces: expected a non-empty (f, 3) or (f, 6) array, got shape {f.shape}")
    if f.min() < 0 or f.max() >= n_vertices:
        raise InputError(f"chamber faces: indices must lie in [0, {n_vertices}), got [{f.min()}, {f.max()}]")
    return f


def _triangle_rule() -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(weights (6,), N (6, 6), dN/ds (6, 6), dN/dt (6, 6))`` [point, node] of the 6-node triangle
    at the degree-4 rule (Dunavant), weights summing to the reference triangle's area 1/2."""
    a1, w1, a2, w2 = 0.445948490915965, 0.223381589678011, 0.091576213509771, 0.109951743655322
    points, weights = [], []
    for a, w in ((a1, w1), (a2, w2)):
        b = 1.0 - 2.0 * a
        points += [(b, a, a), (a, b, a), (a, a, b)]
        weights += [w / 2.0] * 3
    z = np.array(points)  # barycentric (ζ0, ζ1, ζ2) with s = ζ1, t = ζ2
    z0, z1, z2 = z[:, 0], z[:, 1], z[:, 2]
    n = np.stack([z0 * (2 * z0 - 1), z1 * (2 * z1 - 1), z2 * (2 * z2 - 1), 4 * z0 * z1, 4 * z1 * z2, 4 * z2 * z0],
                 axis=1)
    zero = np.zeros_like(z0)
    ds = np.stack([1 - 4 * z0, 4 * z1 - 1, zero, 4 * (z0 - z1), 4 * z2, -4 * z2], axis=1)
    dt = np.stack([1 - 4 * z0, zero, 4 * z2 - 1, -4 * z1, 4 * z1, 4 * (z0 - z2)], axis=1)
    return np.array(weights), n, ds, dt


_RULE = _triangle_rule()


def _quadratic_fields(tri: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """``(u, v, w) (f, points, 3)``: x, ∂x/∂s, ∂x/∂t of 6-node triangles ``tri (f, 6, 3)`` at the rule's points."""
    _, n, ds, dt = _RULE
    return (np.einsum("pa,fai->fpi", n, tri), np.einsum("pa,fai->fpi", ds, tri), np.einsum("pa,fai->fpi", dt, tri))


def _corners(x: ArrayLike, faces: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    points = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    f = _faces(faces, len(points))
    return points[f], f


def signed_chamber_volume(x: ArrayLike, faces: ArrayLike) -> float:
    """Signed enclosed volume (m^3), positive when the triangles point out of the cavity."""
    tri, f = _corners(x, faces)
    if f.shape[1] == 6:
        u, v, w = _quadratic_fields(tri)
        return float(np.einsum("p,fpi,fpi->", _RULE[0], u, np.cross(v, w)) / 3.0)
    return float(np.einsum("fi,fi->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0)


def _sign(x: ArrayLike, faces: ArrayLike) -> float:
    return 1.0 if signed_chamber_volume(x, faces) >= 0 else -1.0


def chamber_volume(x: ArrayLike, faces: ArrayLike) -> float:
    """Volume enclosed by consistently oriented triangles ``faces (f, 3)`` or ``(f, 6)`` at ``x (n, 3)`` m: m^3."""
    return abs(signed_chamber_volume(x, faces))


def element_volume_gradients(x: ArrayLike, faces: ArrayLike) -> NDArray[np.float64]:
    """Per-triangle ``∂V/∂x (f, q, 3)`` m^2 (triangle node, axis), sign included; q = 3 or 6."""
    tri, f = _corners(x, faces)
    s = _sign(x, f)
    if f.shape[1] == 6:
        weights, n, ds, dt = _RULE
        u, v, w = _quadratic_fields(tri)
        return (s / 3.0) * (np.einsum("p,pa,fpi->fai", weights, n, np.cross(v, w))
                            + np.einsum("p,pa,fpi->fai", weights, ds, np.cross(w, u))
                            + np.einsum("p,pa,fpi->fai", weights, dt, np.cross(u, v)))
    return (s / 6.0) * np.stack([np.cross(tri[:, 1], tri[:, 2]), np.cross(tri[:, 2], tri[:, 0]),
                                 np.cross(tri[:, 0], tri[:, 1])], axis=1)


def chamber_volume_gradient(x: ArrayLike, faces: ArrayLike) -> NDArray[np.float64]:
    """``∂V/∂x (3n,)`` m^2 (dof order 3*vertex + axis)."""
    points = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    f = _faces(faces, len(points))
    local = element_volume_gradients(points, f)
    dofs = (3 * f[:, :, None] + np.arange(3)).ravel()
    # numpy's stub types bincount as intp, even with float weights.
    return np.bincount(dofs, weights=local.ravel(), minlength=points.size)  # type: ignore[return-value]


def _skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``[v]_x (k, 3, 3)`` with ``[v]_x w = v x w``."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def element_volume_hessians(x: ArrayLike, faces: ArrayLike) -> NDArray[np.float64]:
    """Per-triangle ``∂²V/∂x² (f, q, q, 3, 3)`` m in layout (node a, node b, axis i, axis k)."""
    tri, f = _corners(x, faces)
    s = _sign(x, f)
    if f.shape[1] == 6:
        # T = u·(v×w): ∂²T/∂u∂v = -[w]x, ∂²T/∂u∂w = [v]x, ∂²T/∂v∂w = -[u]x (and transposes).
        weights, n, ds, dt = _RULE
        u, v, w = _quadratic_fields(tri)
        su, sv, sw = _skew(u), _skew(v), _skew(w)  # (f, points, 3, 3)
        local = np.zeros((len(f), 6, 6, 3, 3))
        for first, second, matrix in ((n, ds, -sw), (n, dt, sv), (ds, dt, -su)):
            coefficient = weights[:, None, None] * first[:, :, None] * second[:, None, :]  # (p, a, b)
            local += np.einsum("pab,fpik->fabik", coefficient, matrix)
            local += np.einsum("pba,fpki->fabik", coefficient, matrix)
        return (s / 3.0) * local
    local = np.zeros((len(f), 3, 3, 3, 3))
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        local[:, a, b] = -_skew(tri[:, c])
        local[:, a, c] = _skew(tri[:, b])
    return (s / 6.0) * local


def chamber_volume_hessian(x: ArrayLike, faces: ArrayLike) -> sp.csr_matrix:
    """``∂²V/∂x² (3n, 3n)`` CSR, m. Symmetric and indefinite."""
    points = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    f = _faces(faces, len(points))
    q = f.shape[1]
    local = element_volume_hessians(points, f).transpose(0, 1, 3, 2, 4).reshape(len(f), 3 * q, 3 * q)
    dofs = (3 * f[:, :, None] + np.arange(3)).reshape(len(f), 3 * q)
    rows = np.repeat(dofs, 3 * q, axis=1).ravel()
    cols = np.tile(dofs, (1, 3 * q)).ravel()
    return sp.csr_matrix((local.ravel(), (rows, cols)), shape=(points.size, points.size))


def check_chamber_faces(faces: ArrayLike, n_vertices: int, name: str = "chamber faces") -> NDArray[np.int64]:
    """Validate that ``faces`` form a closed, consistently oriented surface; return them as int64."""
    f = _faces(faces, n_vertices)
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])  # corners (6-node: the first 3)
    key = directed[:, 0] * n_vertices + directed[:, 1]
    reverse = directed[:, 1] * n_vertices + directed[:, 0]
    if len(np.unique(key)) != len(key):
        raise InputError(f"{name}: inconsistently oriented (an edge is traversed twice in the same direction)")
    if not np.all(np.isin(reverse, key)):
        raise InputError(f"{name}: not closed (some edges have no opposite half-edge)")
    return f
