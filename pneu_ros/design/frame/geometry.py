"""Geometric helpers of the frame stage: point location in tet meshes, surface distances, normals."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ...errors import InputError


def barycentric_in_tets(vertices: np.ndarray, tets: np.ndarray, tet_ids: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Barycentric coordinates ``(p, k, 4)`` of ``points (p, 3)`` in candidate tets ``tet_ids (p, k)``."""
    x = vertices[tets[tet_ids]]  # (p, k, 4, 3)
    edges = np.stack([x[:, :, 1] - x[:, :, 0], x[:, :, 2] - x[:, :, 0], x[:, :, 3] - x[:, :, 0]], axis=-1)
    rhs = points[:, None, :] - x[:, :, 0]
    det = np.linalg.det(edges)
    safe = np.abs(det) > 0
    edges[~safe] = np.eye(3)
    lam = np.linalg.solve(edges, rhs[..., None])[..., 0]
    bary = np.concatenate([1.0 - lam.sum(axis=-1, keepdims=True), lam], axis=-1)
    bary[~safe] = -1.0
    return bary


def locate_points(vertices: np.ndarray, tets: np.ndarray, points: np.ndarray, tolerance: float = 1e-9) -> np.ndarray:
    """Index of a tet containing each point, or -1 (outside the mesh). Works for non-convex meshes.

    Candidates are the tets with the nearest centroids (cKDTree); each is tested with barycentric
    coordinates. The candidate count grows until every point is found or provably outside: a
    point inside tet t is within ``max circumradius`` of t's centroid, so once the k-th candidate
    centroid is farther than that bound the point lies in no tet.

    Args:
        vertices: (n, 3) float64, m. tets: (m, 4) int64. points: (p, 3) float64, m.
        tolerance: barycentric slack (points on shared faces are found in either tet).

    Returns:
        (p,) int64 tet index or -1.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    x = vertices[tets]
    centroid = x.mean(axis=1)
    reach = float(np.sqrt(((x - centroid[:, None, :]) ** 2).sum(axis=2)).max())
    tree = cKDTree(centroid)
    found = np.full(len(points), -1, dtype=np.int64)
    pending = np.arange(len(points))
    k = 8
    while len(pending) and k <= len(tets) * 2:
        kk = min(k, len(tets))
        distance, candidate = tree.query(points[pending], k=kk)
        distance = distance.reshape(len(pending), kk)
        candidate = candidate.reshape(len(pending), kk)
        bary = barycentric_in_tets(vertices, tets, candidate, points[pending])
        inside = np.all(bary >= -tolerance, axis=2)
        hit = inside.any(axis=1)
        first = np.argmax(inside, axis=1)
        found[pending[hit]] = candidate[hit, first[hit]]
        # Points whose k-th candidate is already beyond any tet's reach are outside.
        exhausted = (~hit) & ((distance[:, -1] > reach) | (kk == len(tets)))
        pending = pending[(~hit) & (~exhausted)]
        k *= 4
    return found


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (n, 3) of an outward-oriented surface."""
    cross = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    normal = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normal, faces[:, k], cross)
    return normal / np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]


def surface_distance(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Unsigned distance (p,) m from points to a triangle surface (exact:
    :func:`pneu_ros.mesh.point_surface_distance`, in this module's argument order)."""
    from ...mesh import point_surface_distance

    if len(points) == 0:
        return np.zeros(0)
    return point_surface_distance(points, vertices, faces)


def inside_surface(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Boolean (p,): generalized winding number > 0.5 for a closed surface."""
    tri = vertices[faces][None, :, :, :] - np.asarray(points, dtype=np.float64)[:, None, None, :]
    a, b, c = tri[:, :, 0], tri[:, :, 1], tri[:, :, 2]
    la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
    numerator = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
    denominator = (la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc + np.einsum("pfi,pfi->pf", b, c) * la
                   + np.einsum("pfi,pfi->pf", c, a) * lb)
    winding = np.arctan2(numerator, denominator).sum(axis=1) / (2.0 * np.pi)
    return winding > 0.5


def smoothed_vertex_normals(vertices: np.ndarray, faces: np.ndarray, iterations: int) -> np.ndarray:
    """Vertex normals averaged ``iterations`` times over the one-ring (uniform weights).

    Offsetting along raw normals folds the offset surface at sharp creases of a chamber
    surface; averaged normals vary slowly, so moderate offsets stay free of self-intersections.
    """
    import scipy.sparse as sp

    normal = vertex_normals(vertices, faces)
    if iterations <= 0:
        return normal
    n = len(vertices)
    rows = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2], faces[:, 1], faces[:, 2], faces[:, 0]])
    cols = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0], faces[:, 0], faces[:, 1], faces[:, 2]])
    adjacency = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    adjacency.data[:] = 1.0
    adjacency = adjacency + sp.identity(n, format="csr")
    for _ in range(iterations):
        normal = adjacency @ normal
        normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]
    return normal


def remesh_uniform(vertices: np.ndarray, faces: np.ndarray, edge_length: float, relax_iterations: int = 10
                   ) -> tuple[np.ndarray, np.ndarray, float]:
    """Near-uniform remesh of a closed surface with edges of about ``edge_length`` m.

    Midpoint subdivision (exact geometry) until edges are below half the target, shortest-edge
    collapse (``igl.decimate``) down to the face count of equilateral triangles of the target
    size, then tangential Laplacian relaxation with every vertex projected back onto the input.
    The chamber surfaces from marching cubes have triangles down to 4° and 0.2 mm, which TetGen
    (``-Y`` keeps them) turns into slivers and needless tets; measured on the coarse cylinder:
    minimum angle 4° -> 21°, edges 0.2-3.8 mm -> 0.7-2.8 mm.

    Returns:
        ``(V', F', deviation)`` with deviation the largest distance (m) from an input vertex to
        the new surface.
    """
    import igl

    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    longest = float(np.percentile(np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2), 99))
    levels = int(np.clip(np.ceil(np.log2(max(1.0, longest / (0.5 * edge_length)))), 0, 4))
    fine_v, fine_f = (igl.upsample(vertices, faces, levels) if levels else (vertices, faces))
    target = max(20, int(area / (np.sqrt(3) / 4 * edge_length ** 2)))
    if target >= len(fine_f):
        out_v, out_f = np.asarray(fine_v, dtype=np.float64), np.asarray(fine_f, dtype=np.int64)
    else:
        decimated = igl.decimate(np.asfortranarray(fine_v, dtype=np.float64),
                                 np.asfortranarray(fine_f, dtype=np.int32), target)
        out_v = np.ascontiguousarray(decimated[0], dtype=np.float64)
        out_f = np.ascontiguousarray(decimated[1], dtype=np.int64)
    import scipy.sparse as sp

    n = len(out_v)
    edges = np.vstack([out_f[:, [0, 1]], out_f[:, [1, 2]], out_f[:, [2, 0]]])
    adjacency = sp.csr_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    adjacency = ((adjacency + adjacency.T) > 0).astype(np.float64)
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    for _ in range(relax_iterations):
        normal = vertex_normals(out_v, out_f)
        step = adjacency @ out_v / degree[:, None] - out_v
        step -= np.einsum("ij,ij->i", step, normal)[:, None] * normal
        _, _, projected = igl.point_mesh_squared_distance(out_v + 0.5 * step, vertices, faces)
        out_v = np.ascontiguousarray(projected, dtype=np.float64)
    tri = out_v[out_f]
    volume = np.einsum("fi,fi->f", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
    if volume < 0:
        out_f = out_f[:, ::-1].copy()
    squared, _, _ = igl.point_mesh_squared_distance(vertices, out_v, out_f)
    return out_v, out_f, float(np.sqrt(np.max(squared)))


def offset_surface(vertices: np.ndarray, faces: np.ndarray, distance: float, edge_length: float,
                   cell: float) -> tuple[np.ndarray, np.ndarray]:
    """The outward offset of a closed surface at ``distance`` m, remeshed to ``edge_length``.

    A level set of the (fast-winding-number signed) distance, contoured by marching cubes on a
    grid of about ``cell`` m (``igl.offset_surface``), so it never intersects itself even where
    the surface is concave more tightly than ``distance`` (offsetting along normals folds
    there: measured on the four-chamber cylinder). Then :func:`remesh_uniform`.
    """
    import igl

    extent = float(np.ptp(vertices, axis=0).max()) + 2.0 * distance
    resolution = int(np.clip(np.ceil(extent / cell), 20, 400))
    result = igl.offset_surface(np.ascontiguousarray(vertices, dtype=np.float64),
                                np.ascontiguousarray(faces, dtype=np.int64), float(distance), resolution,
                                igl.SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER)
    level_v = np.ascontiguousarray(result[0], dtype=np.float64)
    level_f = np.ascontiguousarray(result[1], dtype=np.int64)
    if len(level_f) == 0:
        raise InputError(f"offset surface at {distance * 1e3:g} mm is empty")
    out_v, out_f, _ = remesh_uniform(level_v, level_f, edge_length)
    return out_v, out_f


def frame_layer(vertices: np.ndarray, faces: np.ndarray, offset: float, thickness: float, edge_length: float
                ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """The inner and outer offset surfaces ``(V, F)`` of the frame layer of one chamber, m.

    They are the true offsets at ``offset -+ thickness / 2``, each remeshed on its own, so
    their vertices are not stacked above each other: aligned offset copies of one triangulation
    make TetGen (whose ``-Y`` keeps all these surfaces) fill the thin gaps with flat slivers
    (measured: 14 % of the layer tets with a dihedral angle below 10°).
    """
    # The grid must resolve the thinner of the gap to the chamber and the layer itself.
    cell = float(np.clip(min(offset - thickness / 2, thickness), 0.25e-3, 0.5e-3))
    inner = offset_surface(vertices, faces, offset - thickness / 2, edge_length, cell)
    outer = offset_surface(vertices, faces, offset + thickness / 2, edge_length, cell)
    return inner, outer
