"""Principal Green strain directions of the targets: the violated-facet check (paper Sec. 4.2)
and, on each chamber surface, the strain field the frame follows (Sec. 4.3).

The chamber stage computes the field once and stores it in the layout; the frame stage reads
it from there.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ...mesh.surface_strain import face_frames, tangent_principal_strain, triangle_deformation_gradients
from ...mesh.tetmesh import edge_matrices, tet_deformation_gradients
from ..frame.geometry import locate_points


def violated_facets(rest: NDArray[np.float64], targets: tuple[NDArray[np.float64], ...], faces: NDArray[np.int64],
                    max_angle_deg: float, anisotropy_tolerance: float) -> NDArray[np.bool_]:
    """Boundary facets whose principal Green strain directions differ by more than
    ``max_angle_deg`` between two targets (paper Sec. 4.2).

    Principal directions form a cross (the two orthogonal eigenvectors), so the angle is
    taken modulo 90 degrees. A target in which a facet's strain is (nearly) isotropic,
    ``lambda_1 - lambda_2 < anisotropy_tolerance``, has no principal direction there and does
    not take part in the comparison for that facet.
    """
    _, b1, b2, _ = face_frames(rest, faces)
    majors, defined = [], []
    for target in targets:
        major, strains = tangent_principal_strain(triangle_deformation_gradients(rest, target, faces), b1, b2)
        majors.append(major)
        defined.append(strains[:, 0] - strains[:, 1] >= anisotropy_tolerance)
    violated = np.zeros(len(faces), dtype=bool)
    limit = np.radians(max_angle_deg)
    for j in range(len(targets)):
        for k in range(j + 1, len(targets)):
            between_lines = np.arccos(np.clip(np.abs(np.einsum("fi,fi->f", majors[j], majors[k])), 0.0, 1.0))
            difference = np.minimum(between_lines, 0.5 * np.pi - between_lines)  # a cross: modulo 90 degrees
            violated |= defined[j] & defined[k] & (difference > limit)
    return violated


def deformation_gradients_at(tet_vertices: NDArray[np.float64], tets: NDArray[np.int64],
                             deformed: Sequence[NDArray[np.float64]], points: NDArray[np.float64]
                             ) -> NDArray[np.float64]:
    """Deformation gradient per target at each point, from the tet containing it.

    Args:
        tet_vertices: ``(n, 3)`` m rest vertices of the chamber stage's tet mesh. tets: ``(m, 4)``.
        deformed: K arrays ``(n, 3)`` m, the tet mesh deformed to each target.
        points: ``(p, 3)`` m, typically chamber triangle centroids.

    Returns:
        ``(K, p, 3, 3)``. A point outside the mesh takes the tet with the nearest centroid.
    """
    located = locate_points(tet_vertices, tets, points)
    missing = located < 0
    if np.any(missing):
        centroid = tet_vertices[tets].mean(axis=1)
        located[missing] = cKDTree(centroid).query(points[missing])[1]
    chosen = tets[located]
    rest_inverse = np.linalg.inv(edge_matrices(tet_vertices, chosen))
    return np.array([tet_deformation_gradients(tet_vertices, np.asarray(x), chosen, rest_inverse) for x in deformed])


def chamber_strain_field(vertices: NDArray[np.float64], faces: NDArray[np.int64], tet_vertices: NDArray[np.float64],
                         tets: NDArray[np.int64], deformed: Sequence[NDArray[np.float64]]
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """Principal Green strain directions on one chamber surface (paper Sec. 4.3).

    F is taken per target at each triangle's centroid. The paper "simply pick[s] the one
    [target] with the largest eigenvalues": here the target whose area-weighted mean largest
    principal strain over the surface is largest.

    Args:
        vertices, faces: the chamber surface, ``(k, 3)`` m and ``(g, 3)``.
        tet_vertices, tets, deformed: as in :func:`deformation_gradients_at`.

    Returns:
        directions ``(g, 2, 3)`` unit tangent vectors (major, minor), principal strains ``(g, 2)``
        (major first) and the chosen target.
    """
    gradients = deformation_gradients_at(tet_vertices, tets, deformed, vertices[faces].mean(axis=1))
    normal, b1, b2, area = face_frames(vertices, faces)
    results = [tangent_principal_strain(g, b1, b2) for g in gradients]
    target = int(np.argmax([float(np.sum(area * strains[:, 0])) for _, strains in results]))
    major, strains = results[target]
    return np.stack([major, np.cross(normal, major)], axis=1), strains, target
