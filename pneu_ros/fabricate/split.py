r"""Split plan: cut planes through the chambers and the stiffest material (Sec. 6, Fig. 4).

The printer fills every chamber with support material, so the object is printed in pieces
and glued. The paper designs the cuts by hand with one rule: "every cut plane should pass
through chambers and regions filled with the hardest material as much as possible, so that
supporting material can be easily removed and the soft material region is less affected by
the glue". That rule is the score of a candidate plane here:

.. math:: \text{score} = \frac{A_\text{chambers} + \sum_t A_t\, s_t}{A_\text{chambers} + \sum_t A_t}

with :math:`A_t` the area of the plane's section of tet :math:`t` (exact: the section of a
tet by a plane is a triangle or a quadrilateral), :math:`s_t \in [0, 1]` the tet's stiffness
on a log scale, and :math:`A_\text{chambers}` the area cut through the chambers (from their
wall triangles: the section of a closed surface by Green's theorem over the cut segments).

Candidates: the coordinate and principal axes of the object as normals, through each
chamber's centroid and shifted by ±1/4 of its extent. Greedy: while a chamber is still
closed, take the best-scoring candidate that opens it. The pieces are cut from the print
surfaces with manifold3d's exact plane split.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import RefusedError
from ..mesh import TetMesh

# Tet edges as local vertex pairs.
_TET_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


@dataclasses.dataclass(frozen=True)
class CutPlane:
    """A suggested cut: points x with ``normal . x == offset`` (unit normal, offset in m)."""

    normal: tuple[float, float, float]
    offset: float
    score: float
    chamber_area: float
    material_area: float
    opens_chambers: tuple[int, ...]


def plane_basis(normal: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two unit vectors spanning the plane orthogonal to unit ``normal``."""
    helper = np.eye(3)[int(np.argmin(np.abs(normal)))]
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def tet_sections(mesh: TetMesh, normal: ArrayLike, offset: float
                 ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """The plane's section of every tet it crosses.

    Returns:
        ``tets (t,)``, ``areas (t,)`` m^2 and ``polygons (t, 6, 3)`` m: the section polygon's
        corners in order, padded by repeating the first corner.
    """
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    side = mesh.vertices @ n - offset
    s = side[mesh.tets]
    # A vertex on the plane counts as above it (a consistent perturbation), so no section is lost.
    crossed = np.flatnonzero((s.min(axis=1) < 0) & (s.max(axis=1) >= 0))
    if len(crossed) == 0:
        return crossed, np.zeros(0), np.zeros((0, 6, 3))
    x = mesh.vertices[mesh.tets[crossed]]
    si = s[crossed][:, _TET_EDGES[:, 0]]
    sj = s[crossed][:, _TET_EDGES[:, 1]]
    valid = (si < 0) != (sj < 0)
    t = np.where(valid, si / np.where(valid, si - sj, 1.0), 0.0)
    xi = x[:, _TET_EDGES[:, 0]]
    xj = x[:, _TET_EDGES[:, 1]]
    points = xi + t[..., None] * (xj - xi)
    u, w = plane_basis(n)
    center = np.sum(points * valid[..., None], axis=1) / valid.sum(axis=1)[:, None]
    rel = points - center[:, None]
    angle = np.where(valid, np.arctan2(rel @ w, rel @ u), np.inf)
    order = np.argsort(angle, axis=1)
    ordered = np.take_along_axis(points, order[..., None], axis=1)
    count = valid.sum(axis=1)
    pad = np.arange(6)[None] >= count[:, None]
    ordered = np.where(pad[..., None], ordered[:, :1], ordered)
    nxt = np.roll(ordered, -1, axis=1)
    area = 0.5 * np.abs(np.einsum("tki,i->t", np.cross(ordered - center[:, None], nxt - center[:, None]), n))
    return crossed, area, ordered


def surface_section_area(vertices: NDArray[np.float64], faces: NDArray[np.int64], normal: ArrayLike,
                         offset: float) -> float:
    """Area m^2 of the section of the solid bounded by the closed surface ``faces`` by the plane."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    tri = vertices[faces]
    s = tri @ n - offset
    crossed = (s.min(axis=1) < 0) & (s.max(axis=1) >= 0)
    if not np.any(crossed):
        return 0.0
    tri, s = tri[crossed], s[crossed]
    edge_points = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        valid = (s[:, i] < 0) != (s[:, j] < 0)
        t = np.where(valid, s[:, i] / np.where(valid, s[:, i] - s[:, j], 1.0), np.nan)
        edge_points.append(tri[:, i] + t[:, None] * (tri[:, j] - tri[:, i]))
    points = np.stack(edge_points, axis=1)
    has = ~np.isnan(points[..., 0])
    # Each crossed triangle has exactly two cut edges; take them in order.
    first = np.argmax(has, axis=1)
    second = 2 - np.argmax(has[:, ::-1], axis=1)
    a = points[np.arange(len(points)), first]
    b = points[np.arange(len(points)), second]
    face_normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    # Green's theorem needs every segment oriented with the region on its left: d ~ n x n_f.
    flip = np.einsum("fi,fi->f", b - a, np.cross(n, face_normal)) < 0
    a, b = np.where(flip[:, None], b, a), np.where(flip[:, None], a, b)
    origin = n * offset
    return float(abs(0.5 * np.einsum("fi,i->", np.cross(a - origin, b - origin), n)))


def suggest_cut_planes(mesh: TetMesh, stiffness: ArrayLike, chamber_faces: Sequence[ArrayLike],
                       outer_vertex_count: int | None = None, max_planes: int | None = None) -> tuple[CutPlane, ...]:
    """Greedy cut planes until every chamber is opened.

    Args:
        mesh: the design tet mesh (m).
        stiffness: ``(m,)`` in [0, 1] per tet (0 softest, 1 stiffest printed material).
        chamber_faces: per chamber, its wall triangles.
        outer_vertex_count: vertices used for the object's principal axes (default: all).
        max_planes: at most this many planes (default: number of chambers).
    """
    s = np.asarray(stiffness, dtype=np.float64)
    chambers = [np.asarray(f, dtype=np.int64) for f in chamber_faces]
    if not chambers:
        return ()
    points = mesh.vertices[: outer_vertex_count or mesh.n_vertices]
    centered = points - points.mean(axis=0)
    _, _, axes = np.linalg.svd(centered, full_matrices=False)
    normals = [np.eye(3)[k] for k in range(3)]
    for axis in axes:
        if all(abs(float(axis @ other)) < 0.99 for other in normals):
            normals.append(axis / np.linalg.norm(axis))
    candidates = []
    for faces in chambers:
        chamber_points = mesh.vertices[np.unique(faces)]
        center = chamber_points.mean(axis=0)
        for n in normals:
            extent = float(np.ptp(chamber_points @ n))
            for shift in (-0.25, 0.0, 0.25):
                candidates.append((n, float(center @ n + shift * extent)))
    scored = []
    for n, offset in candidates:
        tets, areas, _ = tet_sections(mesh, n, offset)
        chamber_areas = np.array([surface_section_area(mesh.vertices, f, n, offset) for f in chambers])
        material = float(areas.sum())
        total = float(chamber_areas.sum()) + material
        if total <= 0:
            continue
        score = (float(chamber_areas.sum()) + float(np.sum(areas * s[tets]))) / total
        scored.append(CutPlane(normal=(float(n[0]), float(n[1]), float(n[2])), offset=offset, score=score,
                               chamber_area=float(chamber_areas.sum()), material_area=material,
                               opens_chambers=tuple(int(k) for k in np.flatnonzero(chamber_areas > 0))))
    chosen: list[CutPlane] = []
    opened: set[int] = set()
    limit = max_planes if max_planes is not None else len(chambers)
    while len(opened) < len(chambers) and len(chosen) < limit:
        closed = [k for k in range(len(chambers)) if k not in opened]
        options = [p for p in scored if closed[0] in p.opens_chambers and p not in chosen]
        if not options:
            raise RefusedError(f"split plan: no candidate plane opens chamber {closed[0]}")
        # Prefer planes that open more still-closed chambers, then the paper's score.
        best = max(options, key=lambda p: (len(set(p.opens_chambers) - opened), p.score))
        chosen.append(best)
        opened |= set(best.opens_chambers)
    return tuple(chosen)


def split_surface(vertices: NDArray[np.float64], faces: NDArray[np.int64], planes: Sequence[CutPlane]
                  ) -> dict[tuple[int, ...], tuple[NDArray[np.float64], NDArray[np.int64]]]:
    """Cut a closed surface (m) by the planes: ``{side signs (+1/-1 per plane): (V m, F)}``.

    Pieces are computed in millimetres by manifold3d (exact plane split); empty pieces are left out.

    Raises:
        RefusedError: manifold3d does not accept the surface as a 2-manifold.
    """
    import manifold3d

    scale = 1e3
    solid = manifold3d.Manifold(manifold3d.Mesh64(np.ascontiguousarray(vertices * scale, dtype=np.float64),
                                                  np.ascontiguousarray(faces, dtype=np.uint64)))
    if solid.status() != manifold3d.Error.NoError:
        raise RefusedError(f"split plan: manifold3d refuses a print surface ({solid.status()})")
    pieces: dict[tuple[int, ...], manifold3d.Manifold] = {(): solid}
    for plane in planes:
        nxt = {}
        for key, piece in pieces.items():
            above, below = piece.split_by_plane(plane.normal, plane.offset * scale)
            for sign, part in ((1, above), (-1, below)):
                if not part.is_empty():
                    nxt[key + (sign,)] = part
        pieces = nxt
    out = {}
    for key, piece in pieces.items():
        mesh = piece.to_mesh64()
        out[key] = (np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3] / scale,
                    np.asarray(mesh.tri_verts, dtype=np.int64))
    return out
