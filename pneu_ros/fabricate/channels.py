r"""Air channels from each chamber to the outer surface, routed automatically (Sec. 6).

The paper places every channel (2 mm radius) by hand, "through the hardest region as much
as possible" and away from where it would spoil the object's looks. Here the channel's
centre line is a shortest path in the dual graph of the tet mesh (one node per tet, one edge
per shared face, :func:`scipy.sparse.csgraph.dijkstra` from all tets touching the chamber at
once), with the length of each edge multiplied by the mean cost of its two tets:

- always-rigid and stiff material is cheap: cost :math:`1 + (c_\text{soft} - 1)(1 - s)`, with
  :math:`s \in [0, 1]` the tet's modulus on a log scale between the softest and stiffest
  palette material;
- frame tets cost ``frame_cost``, because a channel through a strut changes what the
  optimizer designed;
- tets closer than ``radius + min_wall_thickness`` to another chamber, or closer than
  ``2 radius + min_wall_thickness`` to a channel routed before, are not in the graph.

The path ends on any outer-surface tet, or on those near a given port point. The channel
is the set of points within ``radius`` of the (lightly smoothed) centre line, which runs from
a radius inside the chamber to a radius outside the object; the print surfaces are cut by
that solid exactly (:mod:`pneu_ros.fabricate.csg`), and :func:`channel_is_open` checks on the
cut surfaces that air gets through.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from ..errors import InputError, RefusedError
from ..mesh import TET_FACES, TetMesh
from ..mesh.labels import TetKind
from .parts import face_neighbors


@dataclasses.dataclass(frozen=True)
class ChannelParams:
    """Channel routing settings (lengths in m).

    Attributes:
        radius: channel radius (paper: 2 mm).
        min_wall_thickness: least material between a channel and another cavity.
        soft_cost: cost per metre in the softest material, relative to 1 in the stiffest.
        frame_cost: cost per metre through frame tets.
        port_radius: outer-surface tets within this distance of a given port point are exits.
        smoothing_iterations: Laplacian smoothing passes over the centre line (ends fixed).
    """

    radius: float = 2.0e-3
    min_wall_thickness: float = 1.0e-3
    soft_cost: float = 4.0
    frame_cost: float = 40.0
    port_radius: float = 3.0e-3
    smoothing_iterations: int = 10

    def __post_init__(self) -> None:
        for name in ("radius", "port_radius"):
            if not getattr(self, name) > 0:
                raise InputError(f"fabricate.channel_{name}: must be > 0 m, got {getattr(self, name)}")
        if not self.min_wall_thickness >= 0:
            raise InputError(f"fabricate.min_wall_thickness: must be >= 0 m, got {self.min_wall_thickness}")
        if not (self.soft_cost >= 1 and self.frame_cost >= 1):
            raise InputError("fabricate: channel_soft_cost and channel_frame_cost must be >= 1")
        if self.smoothing_iterations < 0:
            raise InputError("fabricate.channel_smoothing_iterations: must be >= 0")


@dataclasses.dataclass(frozen=True, eq=False)
class Channel:
    """One routed air channel.

    Attributes:
        chamber: chamber index.
        centerline: ``(k, 3) float64`` m, from the chamber wall to the outer surface.
        tets: ``(t,) int64`` tets the channel passes through (centroid within the radius of
            the centre line, and the path's tets); for display: the print surfaces are cut by
            the exact channel solid (:mod:`pneu_ros.fabricate.csg`).
        path_tets: ``(p,) int64`` the shortest path's tets, chamber side first.
        port: ``(3,) float64`` m, where the channel leaves the outer surface.
        length: m, along the centre line.
        cost: the path's weighted length, m.
        removed_volume: m^3 of material the channel takes out (after :func:`route_channels`:
            the volume of ``tets``; :func:`~pneu_ros.fabricate.pipeline.fabricate` sets the exact
            volume of the object inside the channel solid).
        frame_tets_removed: frame tets among ``tets``.
        radius: m.
    """

    chamber: int
    centerline: NDArray[np.float64]
    tets: NDArray[np.int64]
    path_tets: NDArray[np.int64]
    port: NDArray[np.float64]
    length: float
    cost: float
    removed_volume: float
    frame_tets_removed: int
    radius: float


def _face_keys(faces: NDArray[np.int64], n: int) -> NDArray[np.int64]:
    s = np.sort(faces, axis=1).astype(np.int64)
    return (s[:, 0] * n + s[:, 1]) * n + s[:, 2]


def tets_on_faces(mesh: TetMesh, faces: ArrayLike) -> NDArray[np.int64]:
    """Tets with a face among the triangles ``faces (f, 3)``: ``(t,) int64`` sorted."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    keys = _face_keys(mesh.tets[:, TET_FACES].reshape(-1, 3), mesh.n_vertices)
    hit = np.isin(keys, _face_keys(f, mesh.n_vertices))
    return np.unique(np.flatnonzero(hit) // 4)


def _tet_face_centroids_on(mesh: TetMesh, tets: NDArray[np.int64], faces: NDArray[np.int64]) -> NDArray[np.float64]:
    """For each tet in ``tets``, the centroid of one of its faces lying in ``faces``."""
    keys = _face_keys(faces, mesh.n_vertices)
    local = mesh.tets[tets][:, TET_FACES]  # (t, 4, 3)
    local_keys = _face_keys(local.reshape(-1, 3), mesh.n_vertices).reshape(-1, 4)
    which = np.argmax(np.isin(local_keys, keys), axis=1)
    return mesh.vertices[local[np.arange(len(tets)), which]].mean(axis=1)


def point_segment_distances(points: NDArray[np.float64], polyline: NDArray[np.float64],
                            chunk: int = 4_000_000) -> NDArray[np.float64]:
    """Distance ``(k,)`` m from each point ``(k, 3)`` to the polyline ``(s, 3)``."""
    a = polyline[:-1]
    d = polyline[1:] - a
    dd = np.maximum(np.einsum("si,si->s", d, d), 1e-300)
    out = np.empty(len(points))
    step = max(1, chunk // max(1, len(a)))
    for start in range(0, len(points), step):
        p = points[start:start + step]
        rel = p[:, None, :] - a[None]
        t = np.clip(np.einsum("psi,si->ps", rel, d) / dd, 0.0, 1.0)
        closest = rel - t[..., None] * d[None]
        out[start:start + step] = np.sqrt(np.min(np.einsum("psi,psi->ps", closest, closest), axis=1))
    return out


def resample_polyline(polyline: NDArray[np.float64], spacing: float) -> NDArray[np.float64]:
    """Points ``(k, 3)`` along the polyline, its corners included, at most ``spacing`` m apart."""
    line = np.asarray(polyline, dtype=np.float64)
    out = [line[:1]]
    for a, b in zip(line[:-1], line[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    return np.vstack(out)


def channel_is_open(channel: Channel, parts: Sequence[tuple[NDArray[np.float64], NDArray[np.int64]]],
                    vertices: NDArray[np.float64], chamber_faces: Sequence[ArrayLike], outer_faces: ArrayLike,
                    ) -> dict[str, object]:
    """Does air get from the chamber through the channel to the outside, in the print surfaces?

    The centre line, sampled every radius / 4, must start inside its chamber, end outside the
    object, pass through no other chamber, and lie outside every printed part (winding
    numbers, exact): a chain of air points, each within a quarter radius of the next, inside
    a bore the parts leave open. Returns ``open`` and the figures behind it.
    """
    from ..mesh import signed_volume, winding_number

    def inside(points: NDArray[np.float64], v: NDArray[np.float64], faces: ArrayLike) -> NDArray[np.float64]:
        f = np.asarray(faces, dtype=np.int64)
        w = winding_number(points, v, f)
        return w if signed_volume(v, f) > 0 else -w  # either orientation of the input surfaces

    samples = resample_polyline(channel.centerline, channel.radius / 4)
    in_parts = np.zeros(len(samples))
    for v, f in parts:
        in_parts = np.maximum(in_parts, winding_number(samples, v, f))
    starts_in_chamber = bool(inside(samples[:1], vertices, chamber_faces[channel.chamber])[0] > 0.5)
    ends_outside = bool(inside(samples[-1:], vertices, outer_faces)[0] < 0.5)
    others = [k for k in range(len(chamber_faces)) if k != channel.chamber]
    in_other = max((float(inside(samples, vertices, chamber_faces[k]).max()) for k in others), default=0.0)
    blocked = int(np.sum(in_parts > 0.5))
    return {"open": starts_in_chamber and ends_outside and blocked == 0 and in_other < 0.5,
            "starts_in_chamber": starts_in_chamber, "ends_outside": ends_outside,
            "samples": len(samples), "samples_in_material": blocked, "enters_other_chamber": in_other >= 0.5}


def _smooth(polyline: NDArray[np.float64], iterations: int) -> NDArray[np.float64]:
    line = polyline.copy()
    for _ in range(iterations):
        line[1:-1] = 0.5 * line[1:-1] + 0.25 * (line[:-2] + line[2:])
    return line


def _surface_distance(points: NDArray[np.float64], vertices: NDArray[np.float64],
                      faces: NDArray[np.int64]) -> NDArray[np.float64]:
    import igl

    squared, _, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(points), np.ascontiguousarray(vertices),
                                                    np.ascontiguousarray(faces, dtype=np.int64))
    return np.sqrt(np.asarray(squared).reshape(-1))


def route_channels(mesh: TetMesh, youngs_modulus: ArrayLike, tet_kind: ArrayLike,
                   chamber_faces: Sequence[ArrayLike], outer_faces: ArrayLike,
                   params: ChannelParams = ChannelParams(),
                   ports: Mapping[int, ArrayLike] | None = None,
                   modulus_range: tuple[float, float] | None = None) -> tuple[Channel, ...]:
    """Route one channel per chamber, in chamber order.

    Args:
        mesh: the design tet mesh (m).
        youngs_modulus: ``(m,)`` Pa per tet (the printed, quantized moduli).
        tet_kind: ``(m,)`` 0 soft, 1 always-rigid, 2 frame.
        chamber_faces: per chamber, ``(f, 3)`` triangles on its wall (mesh vertex indices).
        outer_faces: ``(f, 3)`` triangles of the outer surface.
        params: routing settings.
        ports: optional ``{chamber: (3,) m}`` port points on or near the outer surface.
        modulus_range: (softest, stiffest) Pa for the stiffness scale (default: min/max of E).

    Raises:
        InputError: a port index or point is invalid.
        RefusedError: no admissible path exists for some chamber.
    """
    e = np.asarray(youngs_modulus, dtype=np.float64).reshape(-1)
    kind = np.asarray(tet_kind, dtype=np.int64).reshape(-1)
    if len(e) != mesh.n_tets or len(kind) != mesh.n_tets:
        raise InputError(f"channels: len(youngs_modulus) = {len(e)}, len(tet_kind) = {len(kind)}, "
                         f"but the mesh has {mesh.n_tets} tets")
    chambers = [np.asarray(f, dtype=np.int64).reshape(-1, 3) for f in chamber_faces]
    outer = np.asarray(outer_faces, dtype=np.int64).reshape(-1, 3)
    ports = dict(ports or {})
    for key in ports:
        if not 0 <= int(key) < len(chambers):
            raise InputError(f"--port: chamber {key} does not exist (the design has {len(chambers)} chambers)")

    centroid = mesh.vertices[mesh.tets].mean(axis=1)
    low, high = modulus_range if modulus_range is not None else (float(e.min()), float(e.max()))
    stiffness = np.clip((np.log(e) - np.log(low)) / max(np.log(high) - np.log(low), 1e-12), 0.0, 1.0)
    cost = 1.0 + (params.soft_cost - 1.0) * (1.0 - stiffness)
    cost[kind == TetKind.FRAME] = params.frame_cost

    neighbors = face_neighbors(mesh.tets)
    rows = np.repeat(np.arange(mesh.n_tets), 4)
    cols = neighbors.ravel()
    keep_edge = cols >= 0
    rows, cols = rows[keep_edge], cols[keep_edge]
    outer_tets = tets_on_faces(mesh, outer)
    chamber_tets = [tets_on_faces(mesh, f) for f in chambers]
    keepout = params.radius + params.min_wall_thickness
    chamber_distance = [_surface_distance(centroid, mesh.vertices, f) for f in chambers]

    channels: list[Channel] = []
    blocked_by_channels = np.zeros(mesh.n_tets, dtype=bool)
    for c, faces in enumerate(chambers):
        allowed = ~blocked_by_channels
        for other in range(len(chambers)):
            if other != c:
                allowed &= chamber_distance[other] > keepout
        sources = chamber_tets[c][allowed[chamber_tets[c]]]
        if ports.get(c) is not None:
            point = np.asarray(ports[c], dtype=np.float64).reshape(-1)
            if point.shape != (3,) or not np.all(np.isfinite(point)):
                raise InputError(f"--port: chamber {c}: expected 3 finite coordinates, got {ports[c]!r}")
            exit_points = _tet_face_centroids_on(mesh, outer_tets, outer)
            targets = outer_tets[np.linalg.norm(exit_points - point, axis=1) <= params.port_radius]
            if len(targets) == 0:
                raise InputError(f"--port: chamber {c}: no outer-surface triangle within "
                                 f"{params.port_radius * 1e3:g} mm of the port point")
        else:
            targets = outer_tets
        targets = targets[allowed[targets]]
        if len(sources) == 0 or len(targets) == 0:
            raise RefusedError(f"channels: chamber {c} has no admissible {'wall' if len(sources) == 0 else 'exit'} "
                               f"tets (other chambers or channels are too close)")
        ok = allowed[rows] & allowed[cols]
        step_length = np.linalg.norm(centroid[rows[ok]] - centroid[cols[ok]], axis=1)
        weight = step_length * 0.5 * (cost[rows[ok]] + cost[cols[ok]])
        graph = coo_matrix((np.maximum(weight, 1e-15), (rows[ok], cols[ok])), shape=(mesh.n_tets, mesh.n_tets)).tocsr()
        distance, predecessors, _ = dijkstra(graph, directed=False, indices=sources, min_only=True,
                                             return_predecessors=True)
        reachable = targets[np.isfinite(distance[targets])]
        if len(reachable) == 0:
            raise RefusedError(f"channels: no path from chamber {c} to the outer surface avoids the other "
                               f"chambers and channels by {keepout * 1e3:g} mm")
        end = int(reachable[np.argmin(distance[reachable])])
        path = [end]
        while predecessors[path[-1]] >= 0:
            path.append(int(predecessors[path[-1]]))
        path_tets = np.array(path[::-1], dtype=np.int64)
        entry = _tet_face_centroids_on(mesh, path_tets[:1], faces)[0]
        port = _tet_face_centroids_on(mesh, path_tets[-1:], outer)[0]
        line = np.vstack([entry, centroid[path_tets], port])
        line = _smooth(line, params.smoothing_iterations)
        # Extend both ends by a radius so the tube opens fully into the chamber and the air.
        start_dir = line[0] - line[1]
        end_dir = line[-1] - line[-2]
        line = np.vstack([line[0] + params.radius * start_dir / max(np.linalg.norm(start_dir), 1e-300), line,
                          line[-1] + params.radius * end_dir / max(np.linalg.norm(end_dir), 1e-300)])
        near = point_segment_distances(centroid, line) <= params.radius
        near &= allowed
        removed = np.union1d(np.flatnonzero(near), path_tets)
        blocked_by_channels |= point_segment_distances(centroid, line) <= 2 * params.radius + params.min_wall_thickness
        channels.append(Channel(
            chamber=c, centerline=line, tets=removed, path_tets=path_tets, port=port,
            length=float(np.sum(np.linalg.norm(np.diff(line[1:-1], axis=0), axis=1))),
            cost=float(distance[end]), removed_volume=float(mesh.volumes[removed].sum()),
            frame_tets_removed=int(np.sum(kind[removed] == 2)), radius=params.radius))
    return tuple(channels)


def channel_connects(mesh: TetMesh, channel_tets: ArrayLike, chamber_faces: ArrayLike, outer_faces: ArrayLike,
                     other_chamber_faces: Sequence[ArrayLike] = ()) -> bool:
    """Flood fill over the removed tets: does air get from the chamber to the outside?

    True when the tets ``channel_tets`` contain a face-connected chain from a tet on the
    chamber wall to a tet on the outer surface, and touch no other chamber (not even at a
    vertex).
    """
    tets = np.unique(np.asarray(channel_tets, dtype=np.int64))
    if len(tets) == 0:
        return False
    for other in other_chamber_faces:
        if np.any(np.isin(mesh.tets[tets], np.asarray(other, dtype=np.int64))):
            return False
    neighbors = face_neighbors(mesh.tets)[tets]
    index = np.full(mesh.n_tets, -1, dtype=np.int64)
    index[tets] = np.arange(len(tets))
    rows = np.repeat(np.arange(len(tets)), 4)
    cols = index[np.maximum(neighbors.ravel(), 0)]
    ok = (neighbors.ravel() >= 0) & (cols >= 0)
    graph = coo_matrix((np.ones(int(ok.sum())), (rows[ok], cols[ok])), shape=(len(tets), len(tets)))
    _, component = connected_components(graph, directed=False)
    at_chamber = np.isin(tets, tets_on_faces(mesh, chamber_faces))
    at_outside = np.isin(tets, tets_on_faces(mesh, outer_faces))
    return bool(np.intersect1d(component[at_chamber], component[at_outside]).size)
