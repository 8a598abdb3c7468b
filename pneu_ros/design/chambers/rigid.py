"""The rigid-region detection of paper Sec. 4.2 (tet F: pneu_ros.mesh.tetmesh; surface F: pneu_ros.mesh.surface_strain).

The greedy clustering grows each region from a random (seeded) seed element over element
adjacency, merging a neighbour ``m`` when ``||F_seed - F_m||_F^2 <= threshold``; a cluster is
rigid when its mean F is within ``r_thres`` of a rotation in the singular-value sense. The same
code runs on tets (3D F) and on boundary triangles (3x3 surface F, see
:func:`pneu_ros.mesh.surface_strain.triangle_deformation_gradients`).

Vectorization: each region grows breadth-first with whole frontiers at a time, so the Python
loop runs once per cluster and once per BFS ring, never once per element.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import sparse

from ...mesh.tetmesh import TET_FACES
from ...mesh.validate import triangle_areas


def tet_adjacency(tets: NDArray[np.int64]) -> NDArray[np.int64]:
    """Pairs ``(p, 2) int64`` of tets sharing a face."""
    faces = np.sort(tets[:, TET_FACES].reshape(-1, 3), axis=1)
    owner = np.repeat(np.arange(len(tets)), 4)
    return _pairs_sharing(faces, owner)


def triangle_adjacency(faces: NDArray[np.int64]) -> NDArray[np.int64]:
    """Pairs ``(p, 2) int64`` of triangles sharing an edge."""
    edges = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    owner = np.repeat(np.arange(len(faces)), 3)
    return _pairs_sharing(edges, owner)


def _pairs_sharing(keys: NDArray[np.int64], owner: NDArray[np.int64]) -> NDArray[np.int64]:
    order = np.lexsort(keys.T[::-1])
    sorted_keys = keys[order]
    same = np.all(sorted_keys[1:] == sorted_keys[:-1], axis=1)
    first = order[:-1][same]
    second = order[1:][same]
    return np.column_stack([owner[first], owner[second]]).astype(np.int64)


def adjacency_matrix(pairs: NDArray[np.int64], n: int) -> sparse.csr_matrix:
    """Symmetric boolean adjacency ``(n, n)`` from element pairs."""
    data = np.ones(2 * len(pairs), dtype=bool)
    rows = np.concatenate([pairs[:, 0], pairs[:, 1]])
    cols = np.concatenate([pairs[:, 1], pairs[:, 0]])
    return sparse.csr_matrix((data, (rows, cols)), shape=(n, n))


def greedy_clusters(gradients: NDArray[np.float64], adjacency: sparse.csr_matrix, threshold: float,
                    seed: int) -> NDArray[np.int64]:
    """Greedy region growing of paper Sec. 4.2 (1).

    Args:
        gradients: ``(m, 3, 3)`` deformation gradients.
        adjacency: ``(m, m)`` CSR element adjacency.
        threshold: merge when ``||F_seed - F_candidate||_F^2 <= threshold`` (paper: 0.03).
        seed: random seed of the seed order, so runs repeat.

    Returns:
        ``(m,) int64`` cluster index per element, 0..c-1.
    """
    m = len(gradients)
    flat = gradients.reshape(m, 9)
    labels = np.full(m, -1, dtype=np.int64)
    order = np.random.default_rng(seed).permutation(m)
    indptr, indices = adjacency.indptr, adjacency.indices
    position = 0
    cluster = 0
    chunk = 1024
    while position < m:
        window = order[position:position + chunk]
        free = np.flatnonzero(labels[window] < 0)
        if len(free) == 0:
            position += chunk
            continue
        position += int(free[0])
        start = order[position]
        reference = flat[start]
        labels[start] = cluster
        frontier = np.array([start])
        while len(frontier):
            counts = indptr[frontier + 1] - indptr[frontier]
            starts = np.repeat(indptr[frontier], counts)
            offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
            candidates = np.unique(indices[starts + offsets])
            candidates = candidates[labels[candidates] < 0]
            close = np.sum((flat[candidates] - reference) ** 2, axis=1) <= threshold
            frontier = candidates[close]
            labels[frontier] = cluster
        cluster += 1
    return labels


def rotation_deviation(gradients: NDArray[np.float64]) -> NDArray[np.float64]:
    """How far each F ``(k, 3, 3)`` is from a rotation, ``(k,)``: ``max(|1/s_min - 1|, |s_max - 1|)``
    over its singular values (paper Sec. 4.2's test against r_thres)."""
    singular = np.linalg.svd(gradients, compute_uv=False)
    with np.errstate(divide="ignore"):
        return np.maximum(np.abs(1.0 / singular[:, -1] - 1.0), np.abs(singular[:, 0] - 1.0))


def rigid_cluster_mask(gradients: NDArray[np.float64], labels: NDArray[np.int64],
                       rigid_threshold: float) -> NDArray[np.bool_]:
    """Per element: does its cluster's mean F satisfy max(|1/s_min - 1|, |s_max - 1|) <= r_thres?"""
    n_clusters = int(labels.max()) + 1
    counts = np.bincount(labels, minlength=n_clusters).astype(np.float64)
    flat = gradients.reshape(len(gradients), 9)
    total = np.stack([np.bincount(labels, weights=flat[:, k], minlength=n_clusters) for k in range(9)], axis=1)
    mean = (total / counts[:, None]).reshape(n_clusters, 3, 3)
    rigid = rotation_deviation(mean) <= rigid_threshold
    return rigid[labels]


def rigid_patches(gradients: NDArray[np.float64], adjacency: sparse.csr_matrix, rest: NDArray[np.float64],
                  faces: NDArray[np.int64], rigid_threshold: float, min_area: float) -> NDArray[np.bool_]:
    """Boundary facets ``(f,)`` in a connected patch of at least ``min_area`` (m²) whose facets
    are each within ``rigid_threshold`` of a rotation (:func:`rotation_deviation`, per facet).

    Not in the paper. Its greedy clusters grow across a patch's border into facets that differ
    from the patch's rotation by less than the gradient threshold, so a flat end that a bend
    only rotates joins the strained sides, and its mean F is no rotation. This finds the patch.
    """
    from scipy.sparse.csgraph import connected_components

    candidate = rotation_deviation(gradients) <= rigid_threshold
    inside = sparse.diags(candidate.astype(np.float64))
    _, component = connected_components(inside @ adjacency @ inside, directed=False)
    patch_area = np.bincount(component, weights=triangle_areas(rest, faces) * candidate)
    return candidate & (patch_area[component] >= min_area)
