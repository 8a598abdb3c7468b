"""Green strain on triangle surfaces: face frames, surface deformation gradients, principal strains.

One home for what the rigid-region detection and the strain-direction check (paper Sec. 4.2)
and the frame's principal directions (Sec. 4.3) all need. Tet deformation gradients live in
:mod:`pneu_ros.mesh.tetmesh`. Shapes: ``f`` triangles; lengths in m; strains dimensionless.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError


def face_frames(vertices: NDArray[np.float64], faces: NDArray[np.int64]
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Unit normal ``(f, 3)``, tangent basis ``b1`` (along the first edge) and ``b2 = n x b1``
    ``(f, 3)``, and area ``(f,)`` in m² per triangle.

    Raises:
        InputError: a triangle has zero area (it has no plane to measure strain in).
    """
    p0, p1, p2 = (vertices[faces[:, k]] for k in range(3))
    cross = np.cross(p1 - p0, p2 - p0)
    double_area = np.linalg.norm(cross, axis=1)
    if np.any(double_area <= 0.0):
        raise InputError("chamber surface: degenerate (zero-area) triangle")
    normal = cross / double_area[:, None]
    b1 = p1 - p0
    b1 /= np.linalg.norm(b1, axis=1)[:, None]
    b2 = np.cross(normal, b1)
    return normal, b1, b2, 0.5 * double_area


def triangle_deformation_gradients(rest: NDArray[np.float64], deformed: NDArray[np.float64],
                                   faces: NDArray[np.int64]) -> NDArray[np.float64]:
    """Surface deformation gradients ``(f, 3, 3)`` of triangles ``(f, 3)``.

    ``F = D' D^+ + n' n^T``: the tangent part maps rest edge vectors onto deformed ones
    (``D^+`` is the pseudo-inverse of the rest edge matrix) and the unit normal maps to the
    deformed unit normal, so a rigidly moved triangle has a rotation as F and its singular
    values are the in-plane stretches and 1.
    """
    rest_edges = np.stack([rest[faces[:, 1]] - rest[faces[:, 0]], rest[faces[:, 2]] - rest[faces[:, 0]]], axis=2)
    deformed_edges = np.stack([deformed[faces[:, 1]] - deformed[faces[:, 0]],
                               deformed[faces[:, 2]] - deformed[faces[:, 0]]], axis=2)
    gram = np.einsum("fki,fkj->fij", rest_edges, rest_edges)
    pseudo_inverse = np.linalg.solve(gram, rest_edges.transpose(0, 2, 1))
    n_rest = np.cross(rest_edges[:, :, 0], rest_edges[:, :, 1])
    n_rest /= np.linalg.norm(n_rest, axis=1, keepdims=True)
    n_def = np.cross(deformed_edges[:, :, 0], deformed_edges[:, :, 1])
    n_def /= np.linalg.norm(n_def, axis=1, keepdims=True)
    return deformed_edges @ pseudo_inverse + np.einsum("fi,fj->fij", n_def, n_rest)


def tangent_principal_strain(deformation_gradients: NDArray[np.float64], b1: NDArray[np.float64],
                             b2: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Principal Green strains ``E = (F^T F - I) / 2`` restricted to each triangle's plane.

    Args:
        deformation_gradients: ``(f, 3, 3)`` F of the material at each triangle.
        b1, b2: ``(f, 3)`` orthonormal tangent basis of each triangle (see :func:`face_frames`).

    Returns:
        major ``(f, 3)``: unit tangent eigenvector of the largest eigenvalue (a line: its sign
        means nothing); eigenvalues ``(f, 2)``: largest first.

    A uniaxial stretch by 1.1 along b1 gives the major direction b1 and strains 0.105 and 0:

    >>> import numpy as np
    >>> b1, b2 = np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]])
    >>> major, strains = tangent_principal_strain(np.diag([1.1, 1.0, 1.0])[None], b1, b2)
    >>> np.abs(major).round(6).tolist(), strains.round(6).tolist()
    ([[1.0, 0.0, 0.0]], [[0.105, 0.0]])
    """
    green = 0.5 * (np.einsum("fki,fkj->fij", deformation_gradients, deformation_gradients) - np.eye(3))
    basis = np.stack([b1, b2], axis=2)  # (f, 3, 2)
    strain_2d = np.einsum("fia,fij,fjb->fab", basis, green, basis)
    values, vectors = np.linalg.eigh(strain_2d)  # ascending
    major = np.einsum("fia,fa->fi", basis, vectors[:, :, 1])
    return major, values[:, ::-1].copy()
