"""Principal Green strain directions: the violated-facet check and the chamber cross field."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.spatial import cKDTree


def tangent_frames(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> NDArray[np.float64]:
    """Orthonormal frames ``(f, 3, 3)`` per triangle: columns t1 (along edge 0-1), t2, unit normal."""
    e1 = vertices[faces[:, 1]] - vertices[faces[:, 0]]
    e2 = vertices[faces[:, 2]] - vertices[faces[:, 0]]
    normal = np.cross(e1, e2)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    t1 = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
    t2 = np.cross(normal, t1)
    return np.stack([t1, t2, normal], axis=2)


def tangent_green_strain(gradients: NDArray[np.float64], frames: NDArray[np.float64]) -> NDArray[np.float64]:
    """Green strain ``E = (F^T F - I) / 2`` restricted to each triangle's tangent plane, ``(f, 2, 2)``."""
    green = 0.5 * (np.einsum("fki,fkj->fij", gradients, gradients) - np.eye(3))
    tangent = frames[:, :, :2]
    return np.einsum("fki,fkl,flj->fij", tangent, green, tangent)


def principal_axes(strain2: NDArray[np.float64]
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Per 2x2 symmetric strain: major-axis angle (rad, in the tangent frame), eigenvalues ``(f, 2)``
    (major first) and anisotropy ``lambda_1 - lambda_2`` ``(f,)``."""
    a, b, c = strain2[:, 0, 0], strain2[:, 0, 1], strain2[:, 1, 1]
    angle = 0.5 * np.arctan2(2.0 * b, a - c)
    anisotropy = np.sqrt((a - c) ** 2 + 4.0 * b * b)
    mean = 0.5 * (a + c)
    eigenvalues = np.column_stack([mean + 0.5 * anisotropy, mean - 0.5 * anisotropy])
    return angle, eigenvalues, anisotropy


def violated_facets(rest: NDArray[np.float64], targets: tuple[NDArray[np.float64], ...], faces: NDArray[np.int64],
                    max_angle_deg: float, anisotropy_tolerance: float) -> NDArray[np.bool_]:
    """Boundary facets whose principal Green strain directions differ by more than
    ``max_angle_deg`` between two targets (paper Sec. 4.2).

    Principal directions form a cross (the two orthogonal eigenvectors), so the angle is
    taken modulo 90 degrees. A target in which a facet's strain is (nearly) isotropic,
    ``lambda_1 - lambda_2 < anisotropy_tolerance``, has no principal direction there and does
    not take part in the comparison for that facet.
    """
    from .rigid import triangle_deformation_gradients

    frames = tangent_frames(rest, faces)
    angles, defined = [], []
    for target in targets:
        strain = tangent_green_strain(triangle_deformation_gradients(rest, target, faces), frames)
        angle, _, anisotropy = principal_axes(strain)
        angles.append(angle)
        defined.append(anisotropy >= anisotropy_tolerance)
    violated = np.zeros(len(faces), dtype=bool)
    limit = np.radians(max_angle_deg)
    for j in range(len(targets)):
        for k in range(j + 1, len(targets)):
            difference = np.abs(np.mod(angles[j] - angles[k] + np.pi / 4, np.pi / 2) - np.pi / 4)
            violated |= defined[j] & defined[k] & (difference > limit)
    return violated


def vertex_gradients(gradients: NDArray[np.float64], tets: NDArray[np.int64], volumes: NDArray[np.float64],
                     n_vertices: int) -> NDArray[np.float64]:
    """Volume-weighted average of the incident tets' F at each vertex, ``(n, 3, 3)``."""
    rows = tets.ravel()
    cols = np.repeat(np.arange(len(tets)), 4)
    weights = np.repeat(volumes, 4)
    incidence = sparse.csr_matrix((weights, (rows, cols)), shape=(n_vertices, len(tets)))
    total = np.asarray(incidence.sum(axis=1)).ravel()
    total[total == 0] = 1.0
    return (incidence @ gradients.reshape(len(tets), 9) / total[:, None]).reshape(n_vertices, 3, 3)


def sample_gradients(points: NDArray[np.float64], rest: NDArray[np.float64], tets: NDArray[np.int64],
                     per_vertex: list[NDArray[np.float64]], tree: cKDTree) -> list[NDArray[np.float64]]:
    """F at ``points (p, 3)`` per target: barycentric interpolation of the per-vertex F in the tet
    whose centroid is nearest (barycentric coordinates clipped to the tet)."""
    _, nearest = tree.query(points)
    corner = rest[tets[nearest]]
    edges = (corner[:, 1:] - corner[:, :1]).transpose(0, 2, 1)
    local = np.linalg.solve(edges, (points - corner[:, 0])[:, :, None])[:, :, 0]
    bary = np.column_stack([1.0 - local.sum(axis=1), local])
    bary = np.clip(bary, 0.0, None)
    bary /= bary.sum(axis=1, keepdims=True)
    return [np.einsum("pc,pcij->pij", bary, field[tets[nearest]]) for field in per_vertex]


def chamber_strain_field(vertices: NDArray[np.float64], faces: NDArray[np.int64], rest: NDArray[np.float64],
                         tets: NDArray[np.int64], per_vertex: list[NDArray[np.float64]], tree: cKDTree
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Principal Green strain directions on a chamber surface (paper Sec. 4.3).

    For each triangle, the target whose largest principal strain is largest is used.

    Returns:
        directions ``(f, 2, 3)`` unit tangent vectors (major, minor), eigenvalues ``(f, 2)``
        (major first) and the chosen target ``(f,) int64``.
    """
    centroids = vertices[faces].mean(axis=1)
    frames = tangent_frames(vertices, faces)
    sampled = sample_gradients(centroids, rest, tets, per_vertex, tree)
    results = [principal_axes(tangent_green_strain(f, frames)) for f in sampled]
    majors = np.stack([eig[:, 0] for _, eig, _ in results], axis=1)
    chosen = np.argmax(majors, axis=1)
    rows = np.arange(len(faces))
    angle = np.stack([a for a, _, _ in results], axis=1)[rows, chosen]
    eigenvalues = np.stack([eig for _, eig, _ in results], axis=1)[rows, chosen]
    t1, t2 = frames[:, :, 0], frames[:, :, 1]
    major = np.cos(angle)[:, None] * t1 + np.sin(angle)[:, None] * t2
    minor = np.cross(frames[:, :, 2], major)
    return np.stack([major, minor], axis=1), eigenvalues, chosen.astype(np.int64)
