"""Smooth chamber surfaces from tet clusters, and their wall-thickness refinement (Sec. 4.2).

Surface reconstruction. The paper samples the cluster boundary and runs Poisson
reconstruction. We rasterize instead: each cluster becomes an indicator on a regular grid,
which is Gaussian-smoothed and contoured by marching cubes (PyMCubes), then decimated
(fast-simplification) and Taubin-smoothed. Why not Poisson: measured on this machine
(shared notes, geometry-and-solvers.md) screened Poisson (pymeshlab/open3d, ~300 MB each)
turned pinch points of the non-manifold cluster boundary into handles (genus 2-5) or produced
self-intersections, and took 0.3-1.9 s; the contour of a smoothed indicator is watertight and
manifold by construction, in about 0.1 s. The grid also gives a head start on the wall
thickness: the indicator is cut, before contouring, to the voxels at least the wall
thickness (plus a margin) from the outer surface and half of it from every other cluster, by
Euclidean distance transforms.

Thickness refinement. Then, as in the paper, Laplacian-deformation iterations move every
chamber vertex closer than the wall thickness to the outer surface or to another chamber
away from it, with the other vertices fixed, until every vertex is clear; distances are
exact point-to-triangle distances (libigl) with inside/outside from winding numbers.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage, sparse

from ...errors import RefusedError
from ...mesh.labels import ChamberLabel

Surface = tuple[NDArray[np.float64], NDArray[np.int64]]


@dataclasses.dataclass(frozen=True)
class SurfaceParams:
    """Chamber surface parameters (lengths in m)."""

    wall_thickness: float = 6e-3
    grid_spacing: float = 0.8e-3
    smoothing_sigma: float = 1.0e-3
    thickness_margin: float = 0.6e-3
    target_edge_length: float = 1.5e-3
    max_decimation: float = 0.6
    relaxation_iterations: int = 3
    taubin_iterations: int = 10
    max_refinement_iterations: int = 30
    laplacian_weight: float = 1.0
    soft_reach: float = 0.0


def _winding(points: NDArray[np.float64], surface: Surface) -> NDArray[np.float64]:
    import igl

    return np.asarray(igl.fast_winding_number(np.ascontiguousarray(surface[0], dtype=np.float64),
                                              np.ascontiguousarray(surface[1], dtype=np.int64),
                                              np.ascontiguousarray(points, dtype=np.float64)))


def _closest(points: NDArray[np.float64], surface: Surface) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    import igl

    squared, _, closest = igl.point_mesh_squared_distance(np.ascontiguousarray(points, dtype=np.float64),
                                                          np.ascontiguousarray(surface[0], dtype=np.float64),
                                                          np.ascontiguousarray(surface[1], dtype=np.int64))
    return np.sqrt(np.asarray(squared)), np.asarray(closest)


def inside_grid(vertices: NDArray[np.float64], faces: NDArray[np.int64], axes: list[NDArray[np.float64]]
                ) -> NDArray[np.bool_]:
    """Inside-the-surface mask on the grid ``axes`` (x, y, z coordinates, m) by z-ray parity.

    Each triangle is intersected with the z-columns under its xy-projection only, so the cost
    is about the number of (triangle, column) crossings, not grid size times face count.
    Columns are nudged by a tiny irrational offset so that no ray hits an edge exactly.
    """
    x, y, z = axes
    h = float(x[1] - x[0]) if len(x) > 1 else 1.0
    x0, y0 = x[0] + 1e-4 * math.pi * h, y[0] + 1e-4 * math.e * h
    tri = vertices[faces]
    low = np.floor((tri[:, :, :2].min(axis=1) - [x0, y0]) / h).astype(np.int64) + 1
    high = np.floor((tri[:, :, :2].max(axis=1) - [x0, y0]) / h).astype(np.int64)
    low = np.maximum(low, 0)
    high = np.minimum(high, [len(x) - 1, len(y) - 1])
    nx_span = np.maximum(high[:, 0] - low[:, 0] + 1, 0)
    ny_span = np.maximum(high[:, 1] - low[:, 1] + 1, 0)
    count = nx_span * ny_span
    owner = np.repeat(np.arange(len(faces)), count)
    local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    ix = low[owner, 0] + local // np.maximum(ny_span[owner], 1)
    iy = low[owner, 1] + local % np.maximum(ny_span[owner], 1)
    px, py = x0 + ix * h, y0 + iy * h
    a, b, c = tri[owner, 0], tri[owner, 1], tri[owner, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    # Triangles seen edge-on (det = 0) never count as a crossing.
    safe = np.where(det != 0, det, 1.0)
    u = ((px - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (py - a[:, 1])) / safe
    v = ((b[:, 0] - a[:, 0]) * (py - a[:, 1]) - (px - a[:, 0]) * (b[:, 1] - a[:, 1])) / safe
    hit = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1)
    z_hit = (a[:, 2] + u * (b[:, 2] - a[:, 2]) + v * (c[:, 2] - a[:, 2]))[hit]
    column = ix[hit] * len(y) + iy[hit]
    # Crossings below each grid z: +1 at the first grid level above every hit, then a cumsum.
    first_above = np.searchsorted(z, z_hit)
    delta = np.zeros((len(x) * len(y), len(z) + 1), dtype=np.int64)
    np.add.at(delta, (column, first_above), 1)
    crossings = np.cumsum(delta[:, :-1], axis=1)
    return (crossings % 2 == 1).reshape(len(x), len(y), len(z))


def rasterize_labels(rest: NDArray[np.float64], tets: NDArray[np.int64], tet_chamber: NDArray[np.int64],
                     outer: Surface, spacing: float, pad: float
                     ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_]]:
    """Grid over the chamber tets' bounding box (padded by ``pad``), with per voxel the chamber
    of the nearest tet centroid (-1 for non-chamber tets) and the inside-the-object mask.

    Returns:
        origin ``(3,)`` m, labels ``(nx, ny, nz) int64``, inside ``(nx, ny, nz) bool``.
    """
    from scipy.spatial import cKDTree

    chamber_tets = tet_chamber >= 0
    corners = rest[tets[chamber_tets]].reshape(-1, 3)
    low = corners.min(axis=0) - pad
    high = corners.max(axis=0) + pad
    shape = np.maximum(np.ceil((high - low) / spacing).astype(int) + 1, 2)
    axes = [low[k] + spacing * np.arange(shape[k]) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = inside_grid(np.asarray(outer[0], dtype=np.float64), np.asarray(outer[1]), axes).reshape(-1)
    labels = np.full(len(grid), -1, dtype=np.int64)
    centroids = rest[tets].mean(axis=1)
    _, nearest = cKDTree(centroids).query(grid[inside])
    labels[inside] = tet_chamber[nearest]
    return low, labels.reshape(shape), inside.reshape(shape)


def _largest_component(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> Surface:
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=True)
    parts = mesh.split(only_watertight=False)
    if len(parts) > 1:
        mesh = max(parts, key=lambda p: len(p.faces))
    mesh.remove_unreferenced_vertices()
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def contour_chambers(origin: NDArray[np.float64], labels: NDArray[np.int64], inside: NDArray[np.bool_],
                     n_chambers: int, params: SurfaceParams) -> list[Surface | None]:
    """Smooth watertight surfaces of each chamber's voxel set, cut to the wall thickness.

    A chamber region too thin to keep anything inside its walls gives None.
    """
    import mcubes
    import trimesh

    h = params.grid_spacing
    sigma = params.smoothing_sigma / h
    # Distance (m) from every inside voxel to the nearest outside voxel.
    to_outside = ndimage.distance_transform_edt(inside) * h
    wall = params.wall_thickness + params.thickness_margin
    # Voronoi cells of the chamber regions: two points at least wall/2 inside their own
    # cells are at least a wall apart, whether the regions touch or not.
    any_chamber = labels >= 0
    _, nearest = ndimage.distance_transform_edt(~any_chamber, return_indices=True)
    owner = labels[tuple(nearest)]
    surfaces: list[Surface | None] = []
    for chamber in range(n_chambers):
        own = labels == chamber
        cell = owner == chamber
        if params.soft_reach > 0:
            # The soft voxels of this chamber's Voronoi cell within soft_reach of its region join
            # it: where the descriptor was undecided between targets next to a chamber.
            near = ndimage.distance_transform_edt(~own) * h <= params.soft_reach
            own = own | ((labels == ChamberLabel.SOFT) & cell & near)
        to_cell_boundary = ndimage.distance_transform_edt(cell) * h if n_chambers > 1 else np.full(labels.shape, np.inf)
        smooth = ndimage.gaussian_filter(own.astype(np.float64), sigma) > 0.5
        keep = smooth & (to_outside >= wall) & (to_cell_boundary >= 0.5 * wall)
        # Less than a smoothing kernel's worth of voxels cannot make a chamber.
        if np.count_nonzero(ndimage.binary_erosion(keep, iterations=max(1, int(round(sigma))))) == 0:
            surfaces.append(None)
            continue
        field = ndimage.gaussian_filter(np.pad(keep, 2).astype(np.float64), sigma)
        vertices, faces = mcubes.marching_cubes(field, 0.5)
        if len(faces) < 4:  # the smoothed indicator never reaches 1/2: no chamber fits
            surfaces.append(None)
            continue
        vertices, faces = _largest_component(origin + (vertices - 2.0) * h, faces.astype(np.int64))
        if len(faces) < 4:  # only degenerate slivers were left after welding
            surfaces.append(None)
            continue
        # Smooth the dense contour first: Taubin on a decimated mesh was measured to fold
        # sliver triangles into self-intersections; on the dense mesh it is safe.
        mesh = trimesh.Trimesh(vertices, faces, process=False)
        trimesh.smoothing.filter_taubin(mesh, iterations=params.taubin_iterations)
        dense = (np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64))
        wanted_faces = max(200, int(float(mesh.area) / (0.433 * params.target_edge_length**2)))
        reduction = min(params.max_decimation, max(0.0, 1.0 - wanted_faces / len(dense[1])))
        surfaces.append(_decimate_checked(dense, reduction, params, f"chamber {chamber}"))
    return surfaces


def _decimate_checked(dense: Surface, reduction: float, params: SurfaceParams, name: str) -> Surface:
    """Decimate, relax tangentially and orient outward; halve the reduction until TetGen finds
    no self-intersection (the surfaces must be usable as holes)."""
    import fast_simplification

    from ...errors import InputError
    from ...mesh.validate import check_no_self_intersection, signed_volume, validate_surface

    while True:
        if reduction > 0.02:
            v, f = fast_simplification.simplify(dense[0], dense[1], reduction)
            v, f = _largest_component(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64))
        else:
            v, f = dense
        v = tangential_relaxation(v, f, params.relaxation_iterations)
        if signed_volume(v, f) < 0:
            f = f[:, ::-1]
        f = np.ascontiguousarray(f, dtype=np.int64)
        try:
            validate_surface(v, f, name)
            check_no_self_intersection(v, f, name)
            return v, f
        except InputError:
            if reduction <= 0.02:
                raise RefusedError(f"{name}: could not build a self-intersection-free surface") from None
            reduction *= 0.5


def tangential_relaxation(vertices: NDArray[np.float64], faces: NDArray[np.int64], iterations: int,
                          step: float = 0.5) -> NDArray[np.float64]:
    """Move each vertex towards its neighbours' centroid within its tangent plane.

    Removes most of the sliver triangles that marching cubes and decimation leave (measured:
    triangles under 5 degrees from about 1 % to under 0.01 %) without changing the shape.
    """
    n = len(vertices)
    edges = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1), axis=0)
    adjacency = sparse.csr_matrix((np.ones(2 * len(edges)), (np.r_[edges[:, 0], edges[:, 1]],
                                                             np.r_[edges[:, 1], edges[:, 0]])), shape=(n, n))
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    incidence = sparse.csr_matrix((np.ones(3 * len(faces)), (faces.ravel(), np.repeat(np.arange(len(faces)), 3))),
                                  shape=(n, len(faces)))
    v = vertices.copy()
    for _ in range(iterations):
        centroid = (adjacency @ v) / degree[:, None]
        face_normals = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
        normal = incidence @ face_normals
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
        move = centroid - v
        move -= np.sum(move * normal, axis=1, keepdims=True) * normal
        v = v + step * move
    return v


def _uniform_laplacian(n: int, faces: NDArray[np.int64]) -> sparse.csr_matrix:
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    adjacency = sparse.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    return (sparse.identity(n) - sparse.diags(1.0 / degree) @ adjacency).tocsr()


def wall_clearance(chambers: list[Surface], outer: Surface) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Per chamber and vertex: the signed clearance (m) to the nearest obstacle and the unit
    direction that increases it.

    Obstacles are the outer surface (clearance = depth inside it, negative outside) and the
    other chambers (clearance = distance outside them, negative inside).
    """
    out = []
    for i, (vertices, _) in enumerate(chambers):
        distance, closest = _closest(vertices, outer)
        inside = _winding(vertices, outer) > 0.5
        clearance = np.where(inside, distance, -distance)
        away = vertices - closest
        direction = np.where(inside[:, None], away, -away)  # deeper into the object
        for j, other in enumerate(chambers):
            if j == i:
                continue
            d_other, c_other = _closest(vertices, other)
            in_other = _winding(vertices, other) > 0.5
            c = np.where(in_other, -d_other, d_other)
            away_other = vertices - c_other
            dir_other = np.where(in_other[:, None], -away_other, away_other)
            closer = c < clearance
            clearance = np.where(closer, c, clearance)
            direction = np.where(closer[:, None], dir_other, direction)
        norm = np.linalg.norm(direction, axis=1, keepdims=True)
        norm[norm == 0] = 1.0
        out.append((clearance, direction / norm))
    return out


def refine_thickness(chambers: list[Surface], outer: Surface,
                     params: SurfaceParams) -> tuple[list[Surface], float, int]:
    """Laplacian-deformation thickness refinement (paper Sec. 4.2, steps 1-3).

    Each violating vertex v at clearance l < t gets the soft target ``v + (t - l) d`` with d
    the clearance direction (the paper moves by half the gap between chambers; the full gap
    converges in fewer rounds and keeps the outer-surface case, where only the chamber moves,
    the same); the other vertices are held by a ten times stiffer weight. The Laplacian of
    the current surface is preserved in a least-squares sense. Iterates until clear.

    Returns:
        the refined chambers, the minimum clearance measured (m) and the iterations used.
    """
    from scipy.sparse.linalg import splu

    t = params.wall_thickness
    current = [(v.copy(), f) for v, f in chambers]
    iteration = 0
    for iteration in range(params.max_refinement_iterations + 1):
        clearances = wall_clearance(current, outer)
        worst = min(float(c.min()) for c, _ in clearances)
        if worst >= t or iteration == params.max_refinement_iterations:
            return current, worst, iteration
        updated = []
        for (vertices, faces), (clearance, direction) in zip(current, clearances, strict=True):
            violating = clearance < t
            if not violating.any():
                updated.append((vertices, faces))
                continue
            # The whole gap for every obstacle (a neighbouring chamber moves too, which only
            # adds clearance), with a small overshoot so that the iteration does not creep
            # towards t from below.
            gap = (t - clearance) * 1.05 + 0.02 * t
            target = vertices + gap[:, None] * direction
            n = len(vertices)
            laplacian = _uniform_laplacian(n, faces)
            weight = np.where(violating, params.laplacian_weight, 10.0 * params.laplacian_weight)
            anchor = np.where(violating[:, None], target, vertices)
            system = (laplacian.T @ laplacian + sparse.diags(weight)).tocsc()
            rhs = laplacian.T @ (laplacian @ vertices) + weight[:, None] * anchor
            solved = splu(system).solve(rhs)
            updated.append((solved, faces))
        current = updated
    return current, worst, iteration
