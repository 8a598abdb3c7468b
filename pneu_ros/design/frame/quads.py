"""Field-aligned quad layout on a triangle surface from two stripe patterns.

The frame lines of one family are the level sets ``phase = 2 pi k`` of a stripe pattern
(Knöppel, Crane, Pinkall, Schröder 2015, "Stripe Patterns on Surfaces"): a unit complex
value ``psi`` per vertex whose phase grows at the rate ``2 pi / l_e`` along a given line field
``X``, found as the smallest eigenvector of

    A psi = lambda B psi,   psi^T A psi = sum_ij w_ij |T_ij(psi_j) - exp(i omega_ij) psi_i|^2,

with ``w_ij`` the (clamped) cotangent weights, ``B`` the lumped vertex areas,
``omega_ij = (2 pi / l_e) <(X_i + s_ij X_j) / 2, p_j - p_i>`` and ``T_ij`` the identity or the
complex conjugation when the line field flips sign across the edge (``s_ij = -1``). Because a
line field has no sign, ``psi`` is a real 2-vector per vertex and ``A`` a real symmetric matrix.

Lines *along* the major direction are stripes whose phase grows along the minor direction, and
vice versa. The quad vertices are the points where a line of one family crosses a line of the
other (one linear solve per triangle); quad edges are the pieces of lines between consecutive
crossings. Triangles where the stripe phase winds (branch points) or the line field flips an
odd number of times carry no line pieces, so lines end there, as at the singularities of a
quad mesh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ...errors import InputError


@dataclass(frozen=True)
class QuadLayout:
    """A field-aligned grid of frame lines on one surface.

    Attributes:
        vertices: (q, 3) float64, m, quad vertices on the surface.
        vertex_face: (q,) int64, surface face containing each quad vertex.
        edges: (e, 2) int64, quad edges (pairs of quad vertex ids).
        edge_family: (e,) int8, 0 = along the major direction, 1 = along the minor direction.
        edge_arc_length: (e,) float64, m, length of the line piece on the surface.
        edge_mid_face: (e,) int64, surface face containing the middle of the line piece.
        edge_mid_point: (e, 3) float64, m, middle of the line piece.
        edge_polylines: e arrays (k, 3) float64, m, the line piece from its first to its second vertex.
    """

    vertices: np.ndarray
    vertex_face: np.ndarray
    edges: np.ndarray
    edge_family: np.ndarray
    edge_arc_length: np.ndarray
    edge_mid_face: np.ndarray
    edge_mid_point: np.ndarray
    edge_polylines: tuple[np.ndarray, ...]


def _cotan_weights(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique edges (i < j) and their clamped cotangent weights; also used for lumped areas."""
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, o = faces[:, (k + 1) % 3], faces[:, (k + 2) % 3], faces[:, k]
        u = vertices[i] - vertices[o]
        v = vertices[j] - vertices[o]
        cot = np.einsum("ij,ij->i", u, v) / np.maximum(np.linalg.norm(np.cross(u, v), axis=1), 1e-300)
        rows.append(np.minimum(i, j))
        cols.append(np.maximum(i, j))
        vals.append(0.5 * cot)
    n = len(vertices)
    w = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    w.sum_duplicates()
    coo = w.tocoo()
    edges = np.stack([coo.row, coo.col], axis=1).astype(np.int64)
    weight = coo.data
    # Negative cotangent weights (obtuse pairs) would make the energy indefinite; clamp to a
    # small positive share of the mean so the graph stays connected.
    weight = np.maximum(weight, 1e-2 * np.abs(weight).mean())
    return edges, weight


def _vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    area = 0.5 * np.linalg.norm(np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                                         vertices[faces[:, 2]] - vertices[faces[:, 0]]), axis=1)
    return np.bincount(faces.ravel(), weights=np.repeat(area / 3.0, 3), minlength=len(vertices))


def vertex_line_field(vertices: np.ndarray, faces: np.ndarray, face_direction: np.ndarray,
                      face_normal: np.ndarray) -> np.ndarray:
    """Average a per-face line field onto vertices, sign-free, via the tensor ``sum a_f d d^T``."""
    area = 0.5 * np.linalg.norm(np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                                         vertices[faces[:, 2]] - vertices[faces[:, 0]]), axis=1)
    n = len(vertices)
    tensor = np.zeros((n, 3, 3))
    outer = area[:, None, None] * np.einsum("fi,fj->fij", face_direction, face_direction)
    normal = np.zeros((n, 3))
    for k in range(3):
        np.add.at(tensor, faces[:, k], outer)
        np.add.at(normal, faces[:, k], area[:, None] * face_normal)
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    projector = np.eye(3)[None] - np.einsum("ni,nj->nij", normal, normal)
    tensor = projector @ tensor @ projector
    _, vectors = np.linalg.eigh(tensor)
    return vectors[:, :, 2]


def stripe_phase(vertices: np.ndarray, faces: np.ndarray, line_field: np.ndarray, spacing: float
                 ) -> tuple[np.ndarray, np.ndarray, dict[tuple[int, int], tuple[float, int]]]:
    """Stripe pattern whose phase grows by 2 pi per ``spacing`` along ``line_field``.

    Returns:
        phase: (n,) float64 rad in (-pi, pi], per vertex, in the vertex's own orientation of X.
        sign: (n_edges,) float64, +1/-1 line-field orientation match per unique edge.
        directed: mapping (i, j) -> (increment of the phase from i to j in i's orientation, s_ij).
    """
    edges, weight = _cotan_weights(vertices, faces)
    i, j = edges[:, 0], edges[:, 1]
    s = np.sign(np.einsum("ij,ij->i", line_field[i], line_field[j]))
    s[s == 0] = 1.0
    frequency = 2.0 * np.pi / spacing
    omega = frequency * 0.5 * np.einsum("ij,ij->i", line_field[i] + s[:, None] * line_field[j],
                                        vertices[j] - vertices[i])
    n = len(vertices)
    # Term |S psi_j - R(omega) psi_i|^2 = |psi_j - S R psi_i|^2 with S = diag(1, s).
    c, sn = np.cos(omega), np.sin(omega)
    m00, m01, m10, m11 = c, -sn, s * sn, s * c  # S @ R
    rows, cols, vals = [], [], []

    def add(r: np.ndarray, q: np.ndarray, v: np.ndarray) -> None:
        rows.append(r)
        cols.append(q)
        vals.append(v)

    for a in range(2):
        add(2 * i + a, 2 * i + a, weight)
        add(2 * j + a, 2 * j + a, weight)
    blocks = ((0, 0, m00), (0, 1, m01), (1, 0, m10), (1, 1, m11))
    for a, b, m in blocks:
        # -(S R) couples psi_j[a] with psi_i[b]; symmetric counterpart.
        add(2 * j + a, 2 * i + b, -weight * m)
        add(2 * i + b, 2 * j + a, -weight * m)
    energy = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(2 * n, 2 * n))
    mass = sp.diags(np.repeat(_vertex_areas(vertices, faces), 2)).tocsc()
    scale = energy.diagonal().mean() / mass.diagonal().mean()
    shift = -1e-6 * scale
    rng = np.random.default_rng(0)
    start = rng.standard_normal(2 * n)
    try:
        _, vec = spla.eigsh(energy, k=1, M=mass, sigma=shift, which="LM", v0=start)
    except (RuntimeError, spla.ArpackNoConvergence) as exc:
        raise InputError(f"chamber surface: stripe pattern eigen-solve failed ({exc})") from None
    # An eigenvector's sign is arbitrary, and ARPACK's follows round-off (the BLAS thread count
    # flipped it on the coarse heart). -psi shifts every stripe by half a period and lays the
    # frame out anew, so the sign is fixed here: psi's overlap with the fixed start vector is > 0.
    if float(start @ (mass @ vec[:, 0])) < 0:
        vec = -vec
    psi = vec[0::2, 0] + 1j * vec[1::2, 0]
    phase = np.angle(psi)
    directed: dict[tuple[int, int], tuple[float, int]] = {}
    for a_, b_, om, sg in zip(i.tolist(), j.tolist(), omega.tolist(), s.tolist(), strict=True):
        delta = om + _wrap(sg * phase[b_] - phase[a_] - om)
        directed[(a_, b_)] = (delta, int(sg))
        directed[(b_, a_)] = (-sg * delta, int(sg))
    return phase, s, directed


def _wrap(x: float) -> float:
    return (x + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class _Segment:
    face: int
    level: float
    ends: tuple[tuple[int, int], tuple[int, int]]  # crossing keys (edge (i<j) packed, m)
    points: tuple[np.ndarray, np.ndarray]


def _family_segments(vertices: np.ndarray, faces: np.ndarray, phase: np.ndarray,
                     directed: dict[tuple[int, int], tuple[float, int]]
                     ) -> tuple[list[_Segment], dict[int, tuple[np.ndarray, float, list[int]]]]:
    """Level-line pieces of one stripe pattern, per face.

    Also returns, per regular face, the local linear phase (corner values in the first corner's
    orientation) so that crossings with the other family can be solved per face.
    """
    segments: list[_Segment] = []
    face_phase: dict[int, tuple[np.ndarray, float, list[int]]] = {}
    two_pi = 2.0 * math.pi
    for f, (a, b, c) in enumerate(faces.tolist()):
        d_ab, s_ab = directed[(a, b)]
        d_ac, s_ac = directed[(a, c)]
        d_bc, s_bc = directed[(b, c)]
        if s_ab * s_bc * s_ac != 1:
            continue  # the line field flips sign around this face: a line-field singularity
        winding = (d_ab + s_ab * d_bc - d_ac) / two_pi
        if abs(winding) > 0.5:
            continue  # a stripe branch point
        pa = phase[a]
        corner = np.array([pa, pa + d_ab, pa + d_ac])
        face_idx = [a, b, c]
        face_phase[f] = (corner, 0.0, face_idx)
        lo, hi = corner.min(), corner.max()
        k_lo = math.ceil(lo / two_pi)
        k_hi = math.floor(hi / two_pi)
        for k in range(k_lo, k_hi + 1):
            level = k * two_pi
            hits: list[tuple[tuple[int, int], np.ndarray]] = []
            for p, q in ((0, 1), (1, 2), (2, 0)):
                fp, fq = corner[p], corner[q]
                if (fp < level) == (fq < level):
                    continue
                t = (level - fp) / (fq - fp)
                vi, vj = face_idx[p], face_idx[q]
                # Canonical crossing key: edge (lo, hi) and the level index m in lo's own orientation.
                if vi < vj:
                    lo_v, t_lo = vi, t
                else:
                    lo_v, t_lo = vj, 1.0 - t
                hi_v = vj if vi < vj else vi
                d_canon, _ = directed[(lo_v, hi_v)]
                m = int(round((phase[lo_v] + t_lo * d_canon) / two_pi))
                key = (lo_v * len(vertices) + hi_v, m)
                point = (1.0 - t) * vertices[vi] + t * vertices[vj]
                hits.append((key, point))
            if len(hits) == 2:
                segments.append(_Segment(face=f, level=level, ends=(hits[0][0], hits[1][0]),
                                         points=(hits[0][1], hits[1][1])))
    return segments, face_phase


def extract_quad_layout(vertices: np.ndarray, faces: np.ndarray, major: np.ndarray, minor: np.ndarray,
                        face_normal: np.ndarray, spacing: float) -> QuadLayout:
    """Field-aligned quad layout with lines every ``spacing`` m along both directions.

    Args:
        vertices: (n, 3) float64, m. faces: (f, 3) int64.
        major, minor: (f, 3) float64 unit tangent directions per face.
        face_normal: (f, 3) float64.
        spacing: expected quad edge length l_e, m.
    """
    if spacing <= 0:
        raise InputError(f"frame.edge_length: must be positive, got {spacing}")
    families = []
    # Family 0 runs along the major direction: its phase grows along the minor direction.
    for grow in (minor, major):
        field = vertex_line_field(vertices, faces, grow, face_normal)
        phase, _, directed = stripe_phase(vertices, faces, field, spacing)
        families.append(_family_segments(vertices, faces, phase, directed))

    # Crossings of a family-0 line with a family-1 line inside one face.
    seg_by_face: list[dict[int, list[int]]] = [{}, {}]
    for fam in range(2):
        for seg_index, seg in enumerate(families[fam][0]):
            seg_by_face[fam].setdefault(seg.face, []).append(seg_index)
    quad_points: list[np.ndarray] = []
    quad_face: list[int] = []
    on_segment: list[dict[int, list[tuple[float, int]]]] = [{}, {}]  # seg -> [(param, quad id)]
    for f in set(seg_by_face[0]) & set(seg_by_face[1]):
        corner0, _, idx = families[0][1][f]
        corner1, _, _ = families[1][1][f]
        corners = vertices[idx]
        for s0 in seg_by_face[0][f]:
            for s1 in seg_by_face[1][f]:
                g0 = families[0][0][s0]
                g1 = families[1][0][s1]
                system = np.array([corner0, corner1, np.ones(3)])
                rhs = np.array([g0.level, g1.level, 1.0])
                try:
                    bary = np.linalg.solve(system, rhs)
                except np.linalg.LinAlgError:
                    continue
                if np.any(bary < -1e-9):
                    continue
                point = bary @ corners
                qid = len(quad_points)
                quad_points.append(point)
                quad_face.append(f)
                for fam, sid, g in ((0, s0, g0), (1, s1, g1)):
                    chord = g.points[1] - g.points[0]
                    denom = float(chord @ chord)
                    param = float((point - g.points[0]) @ chord / denom) if denom > 0 else 0.0
                    on_segment[fam].setdefault(sid, []).append((param, qid))

    edges: list[tuple[int, int]] = []
    family_of: list[int] = []
    arc: list[float] = []
    mid_face: list[int] = []
    mid_point: list[np.ndarray] = []
    polylines: list[np.ndarray] = []
    for fam in range(2):
        _walk_family(families[fam][0], on_segment[fam], quad_points, fam, edges, family_of, arc, mid_face, mid_point,
                     polylines)
    q = len(quad_points)
    return QuadLayout(
        vertices=np.array(quad_points).reshape(q, 3),
        vertex_face=np.array(quad_face, dtype=np.int64),
        edges=np.array(edges, dtype=np.int64).reshape(-1, 2),
        edge_family=np.array(family_of, dtype=np.int8),
        edge_arc_length=np.array(arc, dtype=np.float64),
        edge_mid_face=np.array(mid_face, dtype=np.int64),
        edge_mid_point=np.array(mid_point).reshape(-1, 3),
        edge_polylines=tuple(polylines),
    )


def _walk_family(segments: list[_Segment], on_segment: dict[int, list[tuple[float, int]]],
                 quad_points: list[np.ndarray], family: int, edges: list[tuple[int, int]], family_of: list[int],
                 arc: list[float], mid_face: list[int], mid_point: list[np.ndarray],
                 polylines: list[np.ndarray]) -> None:
    """Chain the line pieces of one family and cut them at quad vertices into quad edges."""
    by_key: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for sid, seg in enumerate(segments):
        for end in range(2):
            by_key.setdefault(seg.ends[end], []).append((sid, end))
    visited = np.zeros(len(segments), dtype=bool)
    for start in range(len(segments)):
        if visited[start]:
            continue
        # Grow the polyline through `start` in both directions.
        chain = [(start, 0)]  # (segment, entry end): traversed from ends[entry] to ends[1-entry]
        visited[start] = True
        for direction in (1, 0):
            sid, entry = start, 0
            exit_end = 1 - entry if direction == 1 else entry
            part: list[tuple[int, int]] = []
            while True:
                key = segments[sid].ends[exit_end]
                nxt = [(s, e) for (s, e) in by_key.get(key, []) if s != sid]
                if len(nxt) != 1 or visited[nxt[0][0]]:
                    break
                sid, entry = nxt[0]
                visited[sid] = True
                part.append((sid, entry))
                exit_end = 1 - entry
            if direction == 1:
                chain.extend(part)
            else:
                chain = [(s, 1 - e) for (s, e) in reversed(part)] + chain
        # Ordered points along the chain: (cumulative arc, kind, payload).
        stations: list[tuple[float, int, np.ndarray, int]] = []  # (s, quad id or -1, point, face)
        s_acc = 0.0
        for sid, entry in chain:
            seg = segments[sid]
            p0 = seg.points[entry]
            p1 = seg.points[1 - entry]
            length = float(np.linalg.norm(p1 - p0))
            hits = on_segment.get(sid, [])
            params = [(h[0] if entry == 0 else 1.0 - h[0], h[1]) for h in hits]
            params.sort()
            stations.append((s_acc, -1, p0, seg.face))
            for t, qid in params:
                stations.append((s_acc + t * length, qid, quad_points[qid], seg.face))
            s_acc += length
        if chain:
            last_sid, last_entry = chain[-1]
            stations.append((s_acc, -1, segments[last_sid].points[1 - last_entry], segments[last_sid].face))
        quad_stations = [k for k, st in enumerate(stations) if st[1] >= 0]
        pairs = list(zip(quad_stations[:-1], quad_stations[1:], strict=True))
        first_sid, first_entry = chain[0]
        last_sid, last_entry = chain[-1]
        closed = len(chain) > 2 and segments[last_sid].ends[1 - last_entry] == segments[first_sid].ends[first_entry]
        if closed and len(quad_stations) >= 2:
            # A closed line (a ring around the chamber): the piece across the chain's start.
            a_k, b_k = quad_stations[-1], quad_stations[0]
            qa, qb = stations[a_k][1], stations[b_k][1]
            length = (s_acc - stations[a_k][0]) + stations[b_k][0]
            k_mid = a_k if s_acc - stations[a_k][0] > stations[b_k][0] else b_k
            edges.append((qa, qb))
            family_of.append(family)
            arc.append(length)
            mid_face.append(stations[k_mid][3])
            mid_point.append(stations[k_mid][2])
            polylines.append(np.array([st[2] for st in stations[a_k:] + stations[:b_k + 1]]))
        for a_k, b_k in pairs:
            qa, qb = stations[a_k][1], stations[b_k][1]
            if qa == qb:
                continue
            s_mid = 0.5 * (stations[a_k][0] + stations[b_k][0])
            # Middle of the piece: the station nearest to s_mid (pieces are ~1 mm, edges ~6 mm).
            k_mid = min(range(a_k, b_k + 1), key=lambda k: abs(stations[k][0] - s_mid))
            edges.append((qa, qb))
            family_of.append(family)
            arc.append(stations[b_k][0] - stations[a_k][0])
            mid_face.append(stations[k_mid][3])
            mid_point.append(stations[k_mid][2])
            polylines.append(np.array([st[2] for st in stations[a_k:b_k + 1]]))


def split_long_edges(layout: QuadLayout, vertices: np.ndarray, faces: np.ndarray, edge_length: float,
                     tolerance: float) -> QuadLayout:
    """Split quad edges that span several cells into pieces of about ``edge_length``.

    Where a line of the other family ends (at a branch point or a line-field singularity) the
    line of this family runs on to the next crossing, and its quad edge spans two cells: a
    T-junction of the quad layout. Such an edge longer than ``(1 + tolerance) edge_length`` is
    cut into ``ceil(chord / ((1 + tolerance) edge_length))`` pieces of equal arc length along its
    line, but only when every piece's chord then lies within ``±tolerance`` of ``edge_length``;
    the new (valence-2) quad vertices are the T-junctions' missing crossings.

    Args:
        layout: the layout to split. vertices (n, 3) m, faces (f, 3): its surface.
        edge_length: l_e, m. tolerance: relative band (0.3 = ±30 %).

    Returns:
        A new QuadLayout (the same object when nothing is split); split pieces keep the family.
    """
    if len(layout.edges) == 0:
        return layout
    chord = np.linalg.norm(layout.vertices[layout.edges[:, 1]] - layout.vertices[layout.edges[:, 0]], axis=1)
    candidates = np.flatnonzero(chord > (1.0 + tolerance) * edge_length)
    plans: dict[int, list[np.ndarray]] = {}  # edge -> its pieces (polylines)
    for e in candidates.tolist():
        # The fewest pieces that can each be short enough; the band check below keeps them long enough.
        pieces = _cut_line(layout.edge_polylines[e], int(math.ceil(chord[e] / ((1.0 + tolerance) * edge_length))))
        if not pieces:
            continue
        piece_chord = np.array([np.linalg.norm(p[-1] - p[0]) for p in pieces])
        if np.all(np.abs(piece_chord / edge_length - 1.0) <= tolerance):
            plans[e] = pieces
    if not plans:
        return layout
    import igl

    new_points = np.array([p[-1] for e in sorted(plans) for p in plans[e][:-1]])
    _, new_faces, _ = igl.point_mesh_squared_distance(new_points, vertices, faces)
    node_vertices = [layout.vertices, new_points]
    node_faces = [layout.vertex_face, np.asarray(new_faces, dtype=np.int64)]
    edges: list[tuple[int, int]] = []
    family: list[int] = []
    arc: list[float] = []
    polylines: list[np.ndarray] = []
    mid_face: list[int] = []  # -1: a split piece, located below
    mid_point: list[np.ndarray] = []
    next_id = len(layout.vertices)
    for e in range(len(layout.edges)):
        if e not in plans:
            edges.append((int(layout.edges[e, 0]), int(layout.edges[e, 1])))
            family.append(int(layout.edge_family[e]))
            arc.append(float(layout.edge_arc_length[e]))
            polylines.append(layout.edge_polylines[e])
            mid_face.append(int(layout.edge_mid_face[e]))
            mid_point.append(layout.edge_mid_point[e])
            continue
        pieces = plans[e]
        ids = [int(layout.edges[e, 0])] + list(range(next_id, next_id + len(pieces) - 1)) + [int(layout.edges[e, 1])]
        next_id += len(pieces) - 1
        for a, b, piece in zip(ids[:-1], ids[1:], pieces, strict=True):
            edges.append((a, b))
            family.append(int(layout.edge_family[e]))
            arc.append(float(np.linalg.norm(np.diff(piece, axis=0), axis=1).sum()))
            polylines.append(piece)
            mid_face.append(-1)
            mid_point.append(piece[len(piece) // 2])
    mid_face_a = np.array(mid_face, dtype=np.int64)
    mid_point_a = np.array(mid_point).reshape(-1, 3)
    located_pieces = mid_face_a < 0
    _, located, _ = igl.point_mesh_squared_distance(mid_point_a[located_pieces], vertices, faces)
    mid_face_a[located_pieces] = np.asarray(located, dtype=np.int64)
    return QuadLayout(
        vertices=np.vstack(node_vertices),
        vertex_face=np.concatenate(node_faces),
        edges=np.array(edges, dtype=np.int64).reshape(-1, 2),
        edge_family=np.array(family, dtype=np.int8),
        edge_arc_length=np.array(arc, dtype=np.float64),
        edge_mid_face=mid_face_a,
        edge_mid_point=mid_point_a,
        edge_polylines=tuple(polylines),
    )


def _cut_line(line: np.ndarray, pieces: int) -> list[np.ndarray]:
    """Cut a polyline (k, 3) into ``pieces`` polylines of equal arc length ([] if it cannot)."""
    if pieces < 2 or len(line) < 2:
        return []
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
    if s[-1] <= 0:
        return []
    out: list[np.ndarray] = []
    start_point, start_index = line[0], 1  # current piece: start_point, line[start_index:i+1], cut
    for j in range(1, pieces):
        target = s[-1] * j / pieces
        i = int(np.searchsorted(s, target, side="right")) - 1  # s[i] <= target < s[i + 1]
        i = min(max(i, 0), len(line) - 2)
        t = (target - s[i]) / max(s[i + 1] - s[i], 1e-300)
        cut = (1.0 - t) * line[i] + t * line[i + 1]
        out.append(np.vstack([start_point[None], line[start_index:i + 1], cut[None]]))
        start_point, start_index = cut, i + 1
    out.append(np.vstack([start_point[None], line[start_index:]]))
    return out
