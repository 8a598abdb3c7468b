"""Quality tetrahedral meshes from closed triangle surfaces, through TetGen (``tetgen`` on PyPI).

The input surfaces are kept exactly (TetGen ``-Y``: no Steiner points on them; ``-M``: no
merging of coplanar facets or close vertices), and the output vertex order is a contract:

    mesh.vertices[:len(outer_vertices)] == outer_vertices        (same order, bit-exact)
    then the vertices of each hole surface, in order,
    then the vertices of each region surface, in order,
    then TetGen's interior Steiner points, then the centroids of split tets.

Target matching in later stages relies on it, so it is verified after every run.

Switch strings are used rather than keyword arguments because the keyword ``maxvolume`` is
ignored by tetgen 0.8.4 unless ``fixedvolume=True`` is also given.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError, RefusedError
from .tetmesh import TetMesh, boundary_faces_of, signed_tet_volumes
from .validate import quiet_stdout, signed_volume, tetgen_workdir

Surface = tuple[NDArray[np.float64], NDArray[np.int64]]

# TetGen's radius-edge ratio bound for quality meshes (its recommended default).
QUALITY_RADIUS_EDGE_RATIO = 1.414


def tetrahedralize(outer_vertices: NDArray[np.float64], outer_faces: NDArray[np.int64],
                   holes: Sequence[Surface] = (),
                   regions: Sequence[tuple] = (),
                   max_volume: float | None = None,
                   quality: bool = True,
                   split_boundary_tets: bool = True,
                   radius_edge_ratio: float = QUALITY_RADIUS_EDGE_RATIO,
                   max_edge_length: float | None = None) -> TetMesh:
    """Tetrahedralize the solid bounded by ``outer`` minus the ``holes``.

    Args:
        outer_vertices: ``(n, 3) float64`` m, closed outward-oriented surface.
        outer_faces: ``(f, 3) int``.
        holes: closed surfaces ``(V (k, 3) m, F)`` strictly inside, meshed as empty chambers.
        regions: ``(V, F, region_id)`` or ``(V, F, region_id, max_volume m^3)``: closed
            surfaces inside the solid whose tets get ``region == region_id``; tets outside
            every region get 0.
        max_volume: upper bound on tet volume, m^3 (None: no bound). Since the input
            surfaces are kept, tets touching them are sized by their triangles instead:
            refine the surface to refine there.
        quality: TetGen quality refinement (``-q``, radius-edge ratio ``radius_edge_ratio``).
        split_boundary_tets: split every tet whose four vertices lie on the boundary
            (outer or hole surfaces) into four at its centroid (paper Sec. 4.1).
        max_edge_length: target interior edge length, m: turned into the volume bound of
            the regular tet with that edge, ``l^3 / (6 sqrt 2)`` (TetGen bounds volume, not
            length). With ``max_volume`` too, the smaller bound wins.

    Returns:
        A :class:`TetMesh` with the vertex order described in the module docstring.

    Raises:
        InputError: bad arrays or a surface TetGen refuses (for example, self-intersecting).
        RefusedError: TetGen ran but changed an input surface.
    """
    import tetgen

    outer = (np.ascontiguousarray(outer_vertices, dtype=np.float64),
             np.ascontiguousarray(outer_faces, dtype=np.int64))
    hole_surfaces = [(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)) for v, f in holes]
    region_specs = []
    for spec in regions:
        if len(spec) not in (3, 4):
            raise InputError(f"regions: expected (V, F, region_id[, max_volume]), got {len(spec)} items")
        region_max = None if len(spec) == 3 or spec[3] is None else float(spec[3])
        region_specs.append((np.asarray(spec[0], dtype=np.float64), np.asarray(spec[1], dtype=np.int64),
                             int(spec[2]), region_max))
    surfaces = [outer, *hole_surfaces, *[(v, f) for v, f, _, _ in region_specs]]
    for k, (v, f) in enumerate(surfaces):
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise InputError(f"tetrahedralize: surface {k} must be (n, 3) vertices and (f, 3) faces, "
                             f"got {v.shape} and {f.shape}")
        if signed_volume(v, f) <= 0:
            raise InputError(f"tetrahedralize: surface {k} is not outward oriented (non-positive volume)")
    if max_volume is not None and not max_volume > 0:
        raise InputError(f"max_volume: must be > 0 m^3, got {max_volume}")
    if max_edge_length is not None:
        if not max_edge_length > 0:
            raise InputError(f"max_edge_length: must be > 0 m, got {max_edge_length}")
        edge_volume = max_edge_length**3 / (6.0 * np.sqrt(2.0))
        max_volume = edge_volume if max_volume is None else min(max_volume, edge_volume)

    offsets = np.cumsum([0] + [len(v) for v, _ in surfaces])
    all_vertices = np.vstack([v for v, _ in surfaces])
    all_faces = np.vstack([f + offsets[k] for k, (_, f) in enumerate(surfaces)])

    generator = tetgen.TetGen(all_vertices, all_faces.astype(np.int32))
    for v, f in hole_surfaces:
        generator.add_hole(_interior_point(v, f, all_vertices, all_faces))
    for v, f, region_id, region_max in region_specs:
        point = _interior_point(v, f, all_vertices, all_faces)
        if region_max is None:
            generator.add_region(region_id, point)
        else:
            generator.add_region(region_id, point, region_max)

    switches = "p"
    if quality:
        switches += f"q{radius_edge_ratio:g}"
    if max_volume is not None:
        switches += f"a{max_volume:.9e}"
    if any(spec[3] is not None for spec in region_specs):
        switches += "a"
    switches += "YMQ"
    if region_specs:
        switches += "A"
    try:
        # tetgen_workdir: TetGen would otherwise leave tetgen-tmpfile_* files in the cwd.
        with tetgen_workdir(), quiet_stdout():
            nodes, elements, attributes, _ = generator.tetrahedralize(switches=switches)
    except RuntimeError as exc:
        message = " ".join(str(exc).split()).rstrip(".")
        raise InputError(f"tetrahedralize: TetGen failed ({message})") from None

    nodes = np.asarray(nodes, dtype=np.float64)
    tets = np.asarray(elements, dtype=np.int64)
    n_input = len(all_vertices)
    if len(nodes) < n_input or not np.array_equal(nodes[:n_input], all_vertices):
        raise RefusedError("tetrahedralize: TetGen reordered or moved input vertices; "
                           "the surface probably has duplicate vertices")
    if region_specs:
        attribute = np.asarray(attributes, dtype=np.float64).reshape(len(tets), -1)[:, 0].astype(np.int64)
        given = np.array([spec[2] for spec in region_specs])
        region = np.where(np.isin(attribute, given), attribute, 0)
    else:
        region = np.zeros(len(tets), dtype=np.int64)

    volumes = signed_tet_volumes(nodes, tets)
    if np.any(volumes < 0):
        tets[volumes < 0] = tets[volumes < 0][:, [0, 2, 1, 3]]
    n_boundary_vertices = int(offsets[1 + len(hole_surfaces)])
    boundary_input = all_faces[: sum(len(f) for _, f in surfaces[: 1 + len(hole_surfaces)])]
    _check_boundary_preserved(tets, boundary_input)

    if split_boundary_tets:
        nodes, tets, region = split_all_boundary_tets(nodes, tets, region, n_boundary_vertices)
    return TetMesh(nodes, tets, region)


def split_all_boundary_tets(vertices: NDArray[np.float64], tets: NDArray[np.int64],
                            region: NDArray[np.int64], n_boundary_vertices: int
                            ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    """Split each tet whose 4 vertices are all boundary vertices (index < ``n_boundary_vertices``).

    Each such tet gets a new vertex at its centroid (appended after all existing vertices)
    and is replaced by four tets, each the original with one vertex swapped for the
    centroid, which keeps the positive orientation.
    """
    return split_tets_at_centroids(vertices, tets, region, np.all(tets < n_boundary_vertices, axis=1))


def split_tets_at_centroids(vertices: NDArray[np.float64], tets: NDArray[np.int64], region: NDArray[np.int64],
                            which: NDArray[np.bool_]
                            ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    """Split the tets ``which (m,) bool`` into four at their centroids (see
    :func:`split_all_boundary_tets`); the centroids are appended after all existing vertices."""
    on_boundary = np.asarray(which, dtype=bool)
    if not np.any(on_boundary):
        return vertices, tets, region
    split = tets[on_boundary]
    centroid_ids = len(vertices) + np.arange(len(split))
    centroids = vertices[split].mean(axis=1)
    children = np.repeat(split[:, None, :], 4, axis=1)
    children[:, np.arange(4), np.arange(4)] = centroid_ids[:, None]
    new_tets = np.vstack([tets[~on_boundary], children.reshape(-1, 4)])
    new_region = np.concatenate([region[~on_boundary], np.repeat(region[on_boundary], 4)])
    return np.vstack([vertices, centroids]), new_tets, new_region


def _check_boundary_preserved(tets: NDArray[np.int64], input_faces: NDArray[np.int64]) -> None:
    produced = np.sort(boundary_faces_of(tets), axis=1)
    expected = np.sort(input_faces, axis=1)
    if len(produced) != len(expected) or not np.array_equal(
            produced[np.lexsort(produced.T[::-1])], expected[np.lexsort(expected.T[::-1])]):
        raise RefusedError(f"tetrahedralize: TetGen changed the boundary triangulation "
                           f"({len(produced)} boundary faces for {len(expected)} input faces)")


def _interior_point(vertices: NDArray[np.float64], faces: NDArray[np.int64],
                    all_vertices: NDArray[np.float64], all_faces: NDArray[np.int64]) -> NDArray[np.float64]:
    """A point strictly inside the closed outward surface ``(vertices, faces)``.

    Casts rays inward from the centroids of its largest faces and takes the midpoint to
    the first surface hit (of any surface, so nested holes are avoided).
    """
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    areas = np.linalg.norm(normals, axis=1)
    all_tri = all_vertices[all_faces]
    best_point, best_gap = None, -1.0
    for k in np.argsort(areas)[::-1][:8]:
        origin = tri[k].mean(axis=0)
        direction = -normals[k] / areas[k]
        t = _ray_hits(origin, direction, all_tri)
        t = t[t > 1e-9 * np.sqrt(areas[k])]
        if len(t) == 0:
            continue
        gap = float(t.min())
        if gap > best_gap:
            best_gap, best_point = gap, origin + 0.5 * gap * direction
    if best_point is None:
        raise InputError("tetrahedralize: cannot find a point inside a hole or region surface")
    return best_point


def _ray_hits(origin: NDArray[np.float64], direction: NDArray[np.float64],
              triangles: NDArray[np.float64]) -> NDArray[np.float64]:
    """Ray parameters t of the ray's hits with ``triangles (f, 3, 3)`` (Moller-Trumbore)."""
    e1 = triangles[:, 1] - triangles[:, 0]
    e2 = triangles[:, 2] - triangles[:, 0]
    p = np.cross(direction, e2)
    det = np.einsum("fi,fi->f", e1, p)
    ok = np.abs(det) > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - triangles[:, 0]
    u = np.einsum("fi,fi->f", s, p) * inv
    q = np.cross(s, e1)
    w = (direction @ q.T) * inv
    t = np.einsum("fi,fi->f", e2, q) * inv
    hit = ok & (u >= 0) & (w >= 0) & (u + w <= 1)
    return t[hit]
