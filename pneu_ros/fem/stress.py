"""Principal stretches and principal Cauchy stresses of a simulated state, per tet (SI units).

What a strength check needs from the FEM: a printed elastomer tears when it is stretched or
stressed beyond its data sheet's elongation and tensile strength at break. The largest
principal stretch is the largest singular value of F; the largest principal Cauchy stress the
largest eigenvalue of σ (:meth:`pneu_ros.fem.ElasticModel.cauchy_stress`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError


def principal_stretches(deformation_gradients: ArrayLike) -> NDArray[np.float64]:
    """``(..., 3)`` the principal stretches (singular values of F, ascending) of ``F (..., 3, 3)``."""
    f = np.asarray(deformation_gradients, dtype=np.float64)
    right_cauchy_green = np.matmul(f.swapaxes(-1, -2), f)
    return np.sqrt(np.maximum(np.linalg.eigvalsh(right_cauchy_green), 0.0))


def principal_stresses(stress: ArrayLike) -> NDArray[np.float64]:
    """``(..., 3)`` Pa, the eigenvalues (ascending) of symmetric stresses ``(..., 3, 3)``."""
    s = np.asarray(stress, dtype=np.float64)
    # numpy's stub types eigvalsh of a float64 array as floating, not float64.
    return np.linalg.eigvalsh(0.5 * (s + s.swapaxes(-1, -2)))  # type: ignore[return-value]


def largest_stretch_and_stress(model: object, positions: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(stretch (m,), stress (m,) Pa)``: each tet's largest principal stretch and Cauchy stress.

    ``model`` is a :class:`pneu_ros.fem.ElasticModel` (the element the designs are optimized with).
    """
    from .elastic import ElasticModel

    if not isinstance(model, ElasticModel):
        raise InputError(f"strength: needs a linear or nodal-pressure tet model, got {type(model).__name__}")
    stretch = principal_stretches(model.deformation_gradients(positions))[:, -1]
    stress = principal_stresses(model.cauchy_stress(positions))[:, -1]
    return stretch, stress


def largest_stretch_gradient(deformation_gradients: ArrayLike, rest_inverse: ArrayLike
                             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(λ (m,), ∂λ/∂x (m, 4, 3) 1/m)``: each linear tet's largest principal stretch and its
    derivative with respect to the tet's four corner positions.

    ``deformation_gradients (m, 3, 3)`` is F = D_s D_m^{-1} and ``rest_inverse (m, 3, 3)`` is D_m^{-1}
    (:func:`pneu_ros.mesh.tetmesh.tet_deformation_gradients`). With v the unit eigenvector of
    FᵀF of the largest eigenvalue λ², ∂λ/∂F = F v vᵀ / λ, and ∂λ/∂D_s = (∂λ/∂F) D_m^{-T}: its
    columns are corners 1 to 3, corner 0 takes minus their sum. (Where the two largest stretches
    coincide λ has no derivative; any eigenvector of the pair gives a subgradient.)
    """
    f = np.asarray(deformation_gradients, dtype=np.float64)
    inverse = np.asarray(rest_inverse, dtype=np.float64)
    eigenvalues, eigenvectors = np.linalg.eigh(np.matmul(f.swapaxes(-1, -2), f))
    stretch = np.sqrt(np.maximum(eigenvalues[:, -1], 0.0))
    direction = eigenvectors[:, :, -1]
    d_f = np.einsum("mij,mj,mk->mik", f, direction, direction) / np.maximum(stretch, 1e-300)[:, None, None]
    d_edges = np.matmul(d_f, inverse.swapaxes(-1, -2))  # (m, 3 coordinates, 3 corners)
    gradient = np.empty((len(f), 4, 3))
    gradient[:, 1:] = d_edges.swapaxes(-1, -2)
    gradient[:, 0] = -gradient[:, 1:].sum(axis=1)
    return stretch, gradient
