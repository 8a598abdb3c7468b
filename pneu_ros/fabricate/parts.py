r"""Watertight print surfaces from labelled tets: one closed surface per material.

The boundary of a set of tets is closed and consistently oriented, but it is a 2-manifold
only where the set is locally a solid: two tets of the set that meet at just an edge or a
vertex make the boundary pinch there, and a slicer or trimesh then sees a non-manifold
edge (four faces on one edge) or a bow-tie vertex.

Repair without changing the geometry (Python loops run only over the pinches):

1. *Pair faces across edges.* Each boundary triangle is paired, across each of its edges,
   with the boundary triangle reached by walking around that edge through face-adjacent
   tets of the set. At a manifold edge this is the only other triangle; at a pinched edge
   it picks the triangle bounding the same fan of tets, which makes the adjacency a
   2-manifold.
2. *Split vertices.* The corners of the triangles at one vertex are grouped into umbrellas
   joined by the pairing (connected components of a corner graph); each umbrella gets its
   own copy of the vertex.
3. *Separate copies.* Copies that share a position are moved a few micrometres into their
   own material, so that formats that weld coincident vertices (STL) keep them apart. A
   copy moves into the kernel of its umbrella (behind every one of its triangles' planes)
   when it has one, so the part only shrinks there; a saddle has none, and its copy moves
   along its inward normal, which can push a triangle up to one step (2 um) into the
   neighbouring material (measured: the pipeline's ``no_overlap`` check). Each split vertex
   is checked for crossing triangles and, if needed, its copies try other directions.

:func:`make_parts_manifold` removes the pinches splitting cannot open (an edge whose fans
are also joined around both its end vertices; a vertex whose copies' triangles cross, for
example between two nested cones) by handing the tets of the smaller fan to the
neighbouring material they share most faces with, or filling the gap (a few tets, reported).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..errors import RefusedError
from ..mesh import TET_FACES

# Local faces containing both local vertices i and j: the two faces opposite the others.
_FACES_WITH_EDGE = {(i, j): tuple(k for k in range(4) if k not in (i, j)) for i in range(4) for j in range(4) if i != j}


@dataclasses.dataclass(frozen=True, eq=False)
class PartSurface:
    """A closed, outward-oriented 2-manifold triangle surface of one material.

    Attributes:
        vertices: ``(n, 3) float64`` m.
        faces: ``(f, 3) int64``.
        source_vertex: ``(n,) int64`` tet-mesh vertex each surface vertex copies.
        face_tet: ``(f,) int64`` tet each triangle bounds.
        n_split_vertices: tet-mesh vertices that needed more than one copy.
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    source_vertex: NDArray[np.int64]
    face_tet: NDArray[np.int64]
    n_split_vertices: int

    @property
    def volume(self) -> float:
        """Enclosed volume, m^3."""
        v = self.vertices[self.faces]
        return float(np.einsum("fi,fi->", v[:, 0], np.cross(v[:, 1], v[:, 2])) / 6.0)


def triangles_intersect(first: NDArray[np.float64], second: NDArray[np.float64],
                        eps: float = 1e-9) -> NDArray[np.bool_]:
    """``(k,) bool``: does triangle ``first[i] (3, 3)`` cross triangle ``second[i]``?

    True when an edge of either triangle passes through the interior of the other
    (Moller-Trumbore on segments, vectorized). Meant for triangles with no shared vertex;
    coplanar overlaps, edges within about 1e-9 rad of parallel to the other plane, and
    touching within ``eps`` (in barycentric and edge parameters) are not counted.
    """
    def edge_hits(tri: NDArray[np.float64], other: NDArray[np.float64]) -> NDArray[np.bool_]:
        hit = np.zeros(len(tri), dtype=bool)
        e1 = other[:, 1] - other[:, 0]
        e2 = other[:, 2] - other[:, 0]
        for i, j in ((0, 1), (1, 2), (2, 0)):
            origin = tri[:, i]
            direction = tri[:, j] - tri[:, i]
            p = np.cross(direction, e2)
            det = np.einsum("ki,ki->k", e1, p)
            # Relative test: an edge (nearly) parallel to the other triangle's plane has a
            # det of rounding size, whose ratios u, w, t are noise; such contacts are not
            # crossings this test is meant to find (see the docstring).
            scale = np.linalg.norm(direction, axis=1) * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
            ok = np.abs(det) > 1e-9 * scale
            inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
            rel = origin - other[:, 0]
            u = np.einsum("ki,ki->k", rel, p) * inv
            q = np.cross(rel, e1)
            w = np.einsum("ki,ki->k", direction, q) * inv
            t = np.einsum("ki,ki->k", e2, q) * inv
            hit |= ok & (u > eps) & (w > eps) & (u + w < 1 - eps) & (t > eps) & (t < 1 - eps)
        return hit

    return edge_hits(first, second) | edge_hits(second, first)


def face_neighbors(tets: NDArray[np.int64]) -> NDArray[np.int64]:
    """``(m, 4) int64``: the tet across local face k of each tet (opposite vertex k), or -1."""
    faces = np.sort(tets[:, TET_FACES].reshape(-1, 3), axis=1)
    _, inverse, counts = np.unique(faces, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    order = np.argsort(inverse, kind="stable")
    slot = np.full(len(faces), -1, dtype=np.int64)
    # Interior faces occur twice, consecutively after sorting by face id: swap the partners.
    shared = counts[inverse[order]] == 2
    first = order[shared][0::2]
    second = order[shared][1::2]
    slot[first] = second
    slot[second] = first
    neighbor = np.where(slot >= 0, slot // 4, -1)
    return neighbor.reshape(-1, 4)


def _boundary_slots(in_set: NDArray[np.bool_], neighbors: NDArray[np.int64]) -> NDArray[np.int64]:
    """Flat slots ``4 * tet + k`` of the faces of set tets whose neighbour is not in the set."""
    across = np.where(neighbors >= 0, in_set[np.maximum(neighbors, 0)], False)
    boundary = in_set[:, None] & ~across
    return np.flatnonzero(boundary.ravel())


def _walk_partner(tet: int, face: int, a: int, b: int, tets: NDArray[np.int64], neighbors: NDArray[np.int64],
                  in_set: NDArray[np.bool_]) -> int:
    """Slot of the set-boundary face reached from ``(tet, face)`` around edge (a, b) inside the set."""
    for _ in range(10_000):
        local = tets[tet]
        i = int(np.flatnonzero(local == a)[0])
        j = int(np.flatnonzero(local == b)[0])
        k1, k2 = _FACES_WITH_EDGE[(i, j)]
        other = k2 if face == k1 else k1
        nxt = int(neighbors[tet, other])
        if nxt < 0 or not in_set[nxt]:
            return 4 * tet + other
        back = int(np.flatnonzero(neighbors[nxt] == tet)[0])
        tet, face = nxt, back
    raise RefusedError("print surfaces: walk around a pinched edge did not terminate")


def extract_part_surface(vertices: NDArray[np.float64], tets: NDArray[np.int64], in_set: NDArray[np.bool_],
                         neighbors: NDArray[np.int64] | None = None,
                         separation: float = 2e-6, separate: bool = True
                         ) -> tuple[PartSurface, NDArray[np.int64], NDArray[np.int64]]:
    """The 2-manifold boundary surface of the tets ``in_set``.

    Args:
        vertices: ``(n, 3) float64`` m.
        tets: ``(m, 4) int64`` positively oriented.
        in_set: ``(m,) bool``.
        neighbors: :func:`face_neighbors` of ``tets`` (computed if None).
        separation: m, how far split copies of one vertex are moved apart (at most 5% of the
            shortest edge at that vertex).
        separate: move split copies apart and verify them (False: leave them coincident).

    Returns:
        The surface, ``(e, 2) int64`` tet-mesh edges that stay non-manifold (empty if none),
        and the tet-mesh vertices whose copies could not be separated without their triangles
        crossing (with ``separate=False``: every split vertex).
    """
    if neighbors is None:
        neighbors = face_neighbors(tets)
    slots = _boundary_slots(in_set, neighbors)
    face_tet = slots // 4
    faces = tets[face_tet][np.arange(len(slots))[:, None], TET_FACES[slots % 4]]
    n_faces = len(faces)
    if n_faces == 0:
        empty = np.zeros((0, 3))
        return (PartSurface(empty, np.zeros((0, 3), np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), 0),
                np.zeros((0, 2), np.int64), np.zeros(0, np.int64))
    slot_to_face = {int(s): k for k, s in enumerate(slots)}

    # Half-edges (face, local edge e from corner e to corner e+1).
    heads = faces
    tails = np.roll(faces, -1, axis=1)
    undirected = np.sort(np.stack([heads, tails], axis=2).reshape(-1, 2), axis=1)
    _, edge_id, edge_count = np.unique(undirected, axis=0, return_inverse=True, return_counts=True)
    edge_id = edge_id.ravel()
    half_count = edge_count[edge_id]
    partner = np.full(3 * n_faces, -1, dtype=np.int64)
    manifold = np.flatnonzero(half_count == 2)
    order = manifold[np.argsort(edge_id[manifold], kind="stable")]
    partner[order[0::2]] = order[1::2]
    partner[order[1::2]] = order[0::2]
    for crowded_half in np.flatnonzero(half_count > 2):
        a, b = int(heads.ravel()[crowded_half]), int(tails.ravel()[crowded_half])
        slot = int(slots[crowded_half // 3])
        target = slot_to_face[_walk_partner(slot // 4, slot % 4, a, b, tets, neighbors, in_set)]
        edges_of_target = np.flatnonzero((heads[target] == b) & (tails[target] == a))
        partner[crowded_half] = 3 * target + int(edges_of_target[0])

    # Corner graph: the corners of the two end vertices of paired half-edges are the same vertex.
    half = np.arange(3 * n_faces)
    face = half // 3
    local = half % 3
    other_face = partner // 3
    other_local = partner % 3
    # Half-edge (f, e) runs corner e -> e+1; its partner (g, e') runs corner e' -> e'+1 reversed.
    rows = np.concatenate([3 * face + local, 3 * face + (local + 1) % 3])
    cols = np.concatenate([3 * other_face + (other_local + 1) % 3, 3 * other_face + other_local])
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * n_faces, 3 * n_faces))
    n_copies, corner_vertex = connected_components(graph, directed=False)
    new_faces = corner_vertex.reshape(-1, 3).astype(np.int64)
    source = np.zeros(n_copies, dtype=np.int64)
    source[corner_vertex] = faces.ravel()
    new_vertices = vertices[source].copy()

    copies_per_source = np.bincount(source, minlength=len(vertices))
    split = copies_per_source[source] > 1
    unresolved = np.zeros(0, dtype=np.int64)
    if not separate:
        unresolved = np.flatnonzero(copies_per_source > 1)
    elif np.any(split):
        unresolved = _separate_copies(new_vertices, new_faces, faces, source, corner_vertex, split, vertices, tets,
                                      face_tet, separation)

    new_undirected = np.sort(np.stack([new_faces, np.roll(new_faces, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    unique_edges, counts = np.unique(new_undirected, axis=0, return_counts=True)
    bad = unique_edges[counts != 2]
    bad_source = np.unique(np.sort(source[bad], axis=1), axis=0) if len(bad) else np.zeros((0, 2), np.int64)
    surface = PartSurface(new_vertices, new_faces, source, face_tet.astype(np.int64),
                          int(np.sum(copies_per_source > 1)))
    return surface, bad_source, unresolved


# A move into the kernel must clear every triangle plane at the copy by this much (the sine of
# the angle): a direction just inside a plane would leave two copies' triangles nearly
# coplanar, and crossing at the rounding level.
KERNEL_MARGIN = 0.05


def _kernel_direction(normals: NDArray[np.float64], first: NDArray[np.float64], candidates: NDArray[np.float64],
                      margin: float = KERNEL_MARGIN, iterations: int = 100) -> NDArray[np.float64] | None:
    """A unit direction d with ``normals @ d <= -margin`` (behind every face plane), or None.

    Tries ``first``, then each of ``candidates``, then the perceptron rule from ``first``
    (subtract the most violated face normal), which finds such a direction when one exists
    with room to spare.
    """
    for d in [first, *candidates]:
        n = np.linalg.norm(d)
        if n > 0 and np.max(normals @ (d / n)) <= -margin:
            return d / n
    d = first / max(float(np.linalg.norm(first)), 1e-300)
    for _ in range(iterations):
        worst = int(np.argmax(normals @ d))
        if normals[worst] @ d <= -margin:
            return d
        d = d - (normals[worst] @ d + 2 * margin) * normals[worst]
        n = np.linalg.norm(d)
        if n == 0:
            return None
        d = d / n
    return d if np.max(normals @ d) <= -margin else None


def _separate_copies(new_vertices: NDArray[np.float64], new_faces: NDArray[np.int64], faces: NDArray[np.int64],
                     source: NDArray[np.int64], corner_vertex: NDArray[np.int64], split: NDArray[np.bool_],
                     vertices: NDArray[np.float64], tets: NDArray[np.int64], face_tet: NDArray[np.int64],
                     separation: float) -> NDArray[np.int64]:
    """Move the copies of each split vertex apart, in place, into their own material.

    A copy moves by a step (at most ``separation``, and 5% of its shortest edge) in the
    kernel of its umbrella when it has one (behind the plane of every triangle at the copy):
    then the moved umbrella bounds a subset of what it bounded before, so the part only
    shrinks there and cannot overlap a neighbouring material. Tried in turn: the umbrella's
    inward (area-weighted) normal, the directions towards the copy's own tets' centroids,
    the perceptron rule. An umbrella without a kernel (a saddle) cannot move without pushing
    some triangle up to one step into the neighbour; it moves along its inward normal (the
    overlap is measured by the pipeline's ``no_overlap`` check), because handing tets over
    instead would change the printed stiffness there, often between soft and rigid.

    Every split vertex is then checked for crossing triangles between its copies; where they
    cross, a copy tries the directions towards its own tets' centroids.

    Returns the tet-mesh vertices whose copies still cross.
    """
    n_copies = len(new_vertices)
    tri = vertices[faces]
    area_normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    unit_normal = area_normal / np.maximum(np.linalg.norm(area_normal, axis=1, keepdims=True), 1e-300)
    direction = np.zeros((n_copies, 3))
    np.add.at(direction, corner_vertex, -np.repeat(area_normal, 3, axis=0))
    length = np.linalg.norm(direction, axis=1)
    direction = direction / np.maximum(length, 1e-300)[:, None]
    heads, tails = faces.ravel(), np.roll(faces, -1, axis=1).ravel()
    shortest = np.full(n_copies, np.inf)
    np.minimum.at(shortest, corner_vertex, np.linalg.norm(vertices[tails] - vertices[heads], axis=1))
    step = np.minimum(separation, 0.05 * shortest)

    # Vectorized first try: the inward normal, accepted at once where it is in the kernel.
    corner_normal = np.repeat(unit_normal, 3, axis=0)
    worst = np.full(n_copies, -np.inf)
    np.maximum.at(worst, corner_vertex, np.einsum("ki,ki->k", corner_normal, direction[corner_vertex]))
    move = split & (length > 0)
    new_vertices[move] += direction[move] * step[move, None]

    corner_face = np.repeat(np.arange(len(new_faces)), 3)
    order = np.argsort(corner_vertex, kind="stable")
    starts = np.searchsorted(corner_vertex[order], np.arange(n_copies + 1))
    faces_of = {int(c): np.unique(corner_face[order[starts[c]:starts[c + 1]]]) for c in np.flatnonzero(split)}
    for c in np.flatnonzero(move & (worst > -KERNEL_MARGIN)):
        origin = vertices[source[c]]
        own = faces_of[int(c)]
        d = _kernel_direction(unit_normal[own], direction[c], vertices[tets[face_tet[own]]].mean(axis=1) - origin)
        if d is not None:
            new_vertices[c] = origin + d * step[c]

    copies_of: dict[int, list[int]] = {}
    for c in np.flatnonzero(split):
        copies_of.setdefault(int(source[c]), []).append(int(c))

    def crossing(groups: list[tuple[int, list[int]]]) -> NDArray[np.bool_]:
        """Per group: do the triangles at ``copy`` cross those at the other copies?"""
        if not groups:
            return np.zeros(0, dtype=bool)
        a_list, b_list, g_list = [], [], []
        for group, (copy, others) in enumerate(groups):
            mine = faces_of[copy]
            theirs = np.unique(np.concatenate([faces_of[o] for o in others]))
            a_list.append(np.repeat(mine, len(theirs)))
            b_list.append(np.tile(theirs, len(mine)))
            g_list.append(np.full(len(mine) * len(theirs), group))
        a, b, g = np.concatenate(a_list), np.concatenate(b_list), np.concatenate(g_list)
        disjoint = ~np.any(new_faces[a][:, :, None] == new_faces[b][:, None, :], axis=(1, 2))
        a, b, g = a[disjoint], b[disjoint], g[disjoint]
        hit = triangles_intersect(new_vertices[new_faces[a]], new_vertices[new_faces[b]])
        return np.bincount(g[hit], minlength=len(groups)) > 0

    groups = [(c, [o for o in copies if o != c]) for copies in copies_of.values() for c in copies]
    unresolved = []
    for crossed, others in [group for group, crosses in zip(groups, crossing(groups), strict=True) if crosses]:
        if not crossing([(crossed, others)])[0]:
            continue
        origin = vertices[source[crossed]]
        for target in vertices[tets[face_tet[faces_of[crossed]]]].mean(axis=1):
            offset = target - origin
            new_vertices[crossed] = origin + offset / np.linalg.norm(offset) * step[crossed]
            if not crossing([(crossed, others)])[0]:
                break
        else:
            unresolved.append(int(source[crossed]))
    return np.unique(np.array(unresolved, dtype=np.int64))


def _vertex_tets(tets: NDArray[np.int64], n_vertices: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """CSR incidence: the tets at vertex v are ``order[starts[v]:starts[v + 1]]``."""
    flat = tets.ravel()
    order = np.argsort(flat, kind="stable")
    starts = np.searchsorted(flat[order], np.arange(n_vertices + 1))
    return order // 4, starts


def _fans(simplex: NDArray[np.int64], tets: NDArray[np.int64], neighbors: NDArray[np.int64],
          in_set: NDArray[np.bool_], incidence: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None
          ) -> list[NDArray[np.int64]]:
    """Face-connected fans of set tets around a vertex or edge, smallest first.

    Two tets that both contain the simplex and share a face share it through that face, so
    plain face adjacency among the tets containing the simplex gives its fans.
    """
    if incidence is None:
        incidence = _vertex_tets(tets, int(tets.max()) + 1)
    tet_of, starts = incidence
    candidates = None
    for vertex in np.asarray(simplex).reshape(-1):
        at = tet_of[starts[int(vertex)]:starts[int(vertex) + 1]]
        candidates = at if candidates is None else np.intersect1d(candidates, at)
    if candidates is None:
        raise ValueError("_fans: the simplex has no vertex")
    around = np.unique(candidates[in_set[candidates]])
    if len(around) < 2:
        return [around]
    index = np.full(len(tets), -1, dtype=np.int64)
    index[around] = np.arange(len(around))
    rows = np.repeat(np.arange(len(around)), 4)
    across = neighbors[around].ravel()
    cols = np.where(across >= 0, index[np.maximum(across, 0)], -1)
    ok = cols >= 0
    graph = coo_matrix((np.ones(int(ok.sum())), (rows[ok], cols[ok])), shape=(len(around), len(around)))
    n_fans, fan = connected_components(graph, directed=False)
    return sorted((around[fan == k] for k in range(n_fans)), key=len)


def _repair(simplex: NDArray[np.int64], material: int, smallest_fan: NDArray[np.int64], tets: NDArray[np.int64],
            label: NDArray[np.int64], neighbors: NDArray[np.int64],
            incidence: tuple[NDArray[np.int64], NDArray[np.int64]]) -> NDArray[np.int64]:
    """Remove a pinch with the fewest changed tets: hand over the smallest fan of the set, or
    fill the smallest gap between its fans (a fan of other material's tets, never channel air).

    Returns the tets whose label changed.
    """
    gaps = [gap for gap in _fans(simplex, tets, neighbors, label != material, incidence)
            if len(gap) and np.all(label[gap] >= 0)]
    if gaps and len(gaps[0]) < len(smallest_fan):
        label[gaps[0]] = material
        return np.asarray(gaps[0], dtype=np.int64)
    return _hand_over(smallest_fan, material, label, neighbors)


def _absorb(simplex: NDArray[np.int64], material: int, level: int, tets: NDArray[np.int64],
            label: NDArray[np.int64], neighbors: NDArray[np.int64],
            incidence: tuple[NDArray[np.int64], NDArray[np.int64]]) -> NDArray[np.int64]:
    """Give ``material`` every printed tet near a pinch that keeps coming back.

    Level 1: the tets containing the whole simplex (an edge becomes interior to the material);
    level 2: those containing any of its vertices; each further level adds a ring of face
    neighbours. Channel air is never filled. Returns the tets whose label changed.
    """
    tet_of, starts = incidence
    vertices = np.asarray(simplex, dtype=np.int64).reshape(-1)
    stars = [tet_of[starts[v]:starts[v + 1]] for v in vertices]
    region = stars[0]
    for star in stars[1:]:
        region = np.intersect1d(region, star) if level == 1 else np.union1d(region, star)
    for _ in range(max(0, level - 2)):
        ring = neighbors[region].ravel()
        region = np.union1d(region, ring[ring >= 0])
    region = np.unique(region)
    changed = region[(label[region] >= 0) & (label[region] != material)]
    label[changed] = material
    return changed


def _hand_over(tets_to_move: NDArray[np.int64], material: int, label: NDArray[np.int64],
               neighbors: NDArray[np.int64]) -> NDArray[np.int64]:
    """Give each tet the label it shares most faces with (another material before air); return the moved tets."""
    moved = []
    for t in tets_to_move:
        across = neighbors[t][neighbors[t] >= 0]
        others = label[across][label[across] != material]
        if len(others) == 0:
            continue
        values, counts = np.unique(others, return_counts=True)
        order = np.lexsort((-counts, values < 0))
        label[t] = int(values[order[0]])
        moved.append(int(t))
    return np.array(moved, dtype=np.int64)


def make_parts_manifold(vertices: NDArray[np.float64], tets: NDArray[np.int64], label: NDArray[np.int64],
                        separation: float = 2e-6, max_rounds: int = 40
                        ) -> tuple[dict[int, PartSurface], NDArray[np.int64], int]:
    """One 2-manifold surface per label >= 0 (label -1: no material, e.g. a channel).

    Pinched vertices are split (module docstring). Pinches that splitting cannot open
    (pinched edges, and vertices whose copies' triangles would cross) are removed with the
    fewest changed tets: the smallest fan of the set there goes to the material (or channel
    air) it shares most faces with, or the smallest gap between its fans is filled.

    Moving a tet can pinch another material, or the same one next door, and two repairs can
    undo each other for ever (a tet flipping between two materials). A pinch met a third time
    is therefore removed by :func:`_absorb` instead, on a wider region each time it returns,
    so the rounds end.

    Args:
        vertices: ``(n, 3) float64`` m.
        tets: ``(m, 4) int64``.
        label: ``(m,) int64`` material per tet, -1 for none.
        separation: see :func:`extract_part_surface`, m.
        max_rounds: rounds of reassigning tets.

    Returns:
        ``({label: surface}, final label (m,), number of tets whose label changed)``.

    Raises:
        RefusedError: some edge is still non-manifold after the rounds.
    """
    original = np.asarray(label, dtype=np.int64).copy()
    label = original.copy()
    neighbors = face_neighbors(tets)
    incidence = _vertex_tets(tets, len(vertices))
    seen: dict[tuple[int, ...], int] = {}
    for _ in range(max_rounds):
        moved = 0
        for material in (int(k) for k in np.unique(label[label >= 0])):
            _, bad_edges, unresolved = extract_part_surface(vertices, tets, label == material, neighbors,
                                                            separation)
            # Splitting cannot open a pinched edge whose fans are joined around both ends,
            # nor every pinched vertex (the copies' triangles may cross, for example between
            # nested cones).
            for simplex in [*bad_edges, *unresolved[:, None]]:
                key = (material, *sorted(int(v) for v in simplex))
                repeats = seen.get(key, 0)
                seen[key] = repeats + 1
                if repeats < 2:
                    # A pinch met a second time may just be the next step of a repair.
                    fans = _fans(simplex, tets, neighbors, label == material, incidence)
                    changed = _repair(simplex, material, fans[0], tets, label, neighbors, incidence)
                else:
                    changed = _absorb(simplex, material, repeats - 1, tets, label, neighbors, incidence)
                moved += len(changed)
        if moved == 0:
            break
    surfaces: dict[int, PartSurface] = {}
    for material in np.unique(label[label >= 0]):
        surface, bad_edges, _ = extract_part_surface(vertices, tets, label == material, neighbors, separation)
        if len(bad_edges):
            raise RefusedError(f"print surfaces: material {int(material)} keeps {len(bad_edges)} non-manifold "
                               f"edge(s) after repair")
        surfaces[int(material)] = surface
    return surfaces, label, int(np.sum(label != original))
