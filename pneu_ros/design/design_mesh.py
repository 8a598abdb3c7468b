"""The design tet mesh that carries the frame's materials (paper Sec. 5.1).

The paper meshes the union of the frame solids as TetGen regions. On this machine TetGen's
quality switches fail on a manifold3d union of hundreds of struts (sliver triangles where
struts meet; see ``notes/geometry-and-solvers.md``), and the strut/node junctions of the
paper's construction produce triangles 0.1 mm wide for ``l_e = 6 mm``, ``r = 1 mm``. So the
frame is meshed as a *layer*: the two offset surfaces of each chamber at ``offset -+ r/2``
(true distance offsets, remeshed; see :func:`pneu_ros.design.frame.geometry.frame_layer`) are given to
TetGen as region surfaces and meshed with quality. A tet of the layer belongs to

* the strut of quad edge ``e`` when its centroid is within ``r/2`` of edge ``e``'s line
  (lifted to the layer's mid-surface), measured in the tangent plane, and within the central
  ``strut_length_factor`` share of the edge's length (the paper's rectangular solid);
* the node of quad vertex ``q`` when it is not in a strut and its centroid lies in the convex
  hull of the end faces of ``q``'s struts, projected onto ``q``'s tangent plane (the paper's
  convex hull);

and one group per quad edge or quad vertex is one material variable. The realized strut width
(group volume over strut length times layer thickness) is measured and reported against r.

The outer surface is kept exactly (same vertices, same order) so targets still match vertex
by vertex; the chamber surfaces, as remeshed by the frame stage (``surface_edge_length``), are
holes. Always-rigid labels are transferred from the first
mesh: a tet is always-rigid when its centroid lies in an always-rigid tet of the first mesh
(barycentric test on kd-tree candidates, valid for non-convex meshes), never when it is frame.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull, cKDTree

from ..errors import InputError
from ..mesh import TET_FACES, TetMesh
from ..mesh.labels import ChamberLabel, TetKind
from .frame.geometry import locate_points
from .frame.structure import FrameParams, FrameStructure

KIND_SOFT = TetKind.SOFT
KIND_RIGID = TetKind.RIGID
KIND_FRAME = TetKind.FRAME

REGION_OTHER = 0
REGION_LAYER = 1
REGION_GAP = 2


@dataclass(frozen=True, eq=False)
class DesignMesh:
    """The conforming design mesh and its material layout (stage contract).

    Attributes:
        mesh: TetMesh, m; ``mesh.vertices[:n_outer]`` are the outer surface's vertices in order.
        tet_kind: (m,) int8, 0 soft, 1 always-rigid, 2 frame.
        tet_group: (m,) int64, frame group 0..n_groups-1, or -1.
        n_groups: number of frame groups (material variables beta).
        chamber_faces: per chamber, (f, 3) int64 boundary triangles (indices into mesh.vertices).
        outer_faces: (f, 3) int64 outer surface triangles (indices into mesh.vertices).
        targets: K arrays (n_outer, 3) m, target positions of the outer vertices.
        target_names, chamber_names: names.
        group_kind: (n_groups,) int8, 0 strut (quad edge), 1 node (quad vertex).
        group_source: (n_groups,) int64, the quad edge or quad vertex id in the FrameStructure.
        metrics: Table 1 counts, mesh quality, strut width, timings.
    """

    mesh: TetMesh
    tet_kind: np.ndarray
    tet_group: np.ndarray
    n_groups: int
    chamber_faces: tuple[np.ndarray, ...]
    outer_faces: np.ndarray
    targets: tuple[np.ndarray, ...]
    target_names: tuple[str, ...]
    chamber_names: tuple[str, ...]
    group_kind: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int8))
    group_source: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def n_outer_vertices(self) -> int:
        return int(len(self.targets[0])) if self.targets else int(self.outer_faces.max() + 1)

    def table1(self) -> dict[str, int]:
        """Counts as in the paper's Table 1."""
        return dict(self.metrics.get("table1", {}))

    def save(self, directory: str | Path) -> None:
        """Write ``design_mesh.npz`` (everything), ``design_mesh.json`` (metrics) and
        ``design_mesh.vtu`` (mm; cell data region, kind, group) into ``directory``."""
        from ..atomic import atomic_path, write_text_atomic
        from ..mesh import write_tet_mesh

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, np.ndarray] = {
            "vertices": self.mesh.vertices, "tets": self.mesh.tets, "region": self.mesh.region,
            "tet_kind": self.tet_kind, "tet_group": self.tet_group, "n_groups": np.array(self.n_groups),
            "outer_faces": self.outer_faces, "n_chambers": np.array(len(self.chamber_faces)),
            "n_targets": np.array(len(self.targets)), "group_kind": self.group_kind,
            "group_source": self.group_source,
        }
        for i, f in enumerate(self.chamber_faces):
            arrays[f"chamber_faces_{i}"] = f
        for k, t in enumerate(self.targets):
            arrays[f"target_{k}"] = t
        with atomic_path(d / "design_mesh.npz") as tmp:
            with open(tmp, "wb") as handle:
                # mypy checks the ** values against allow_pickle: bool too (no key here is allow_pickle).
                np.savez_compressed(handle, **arrays)  # type: ignore[arg-type]
        meta = {"target_names": list(self.target_names), "chamber_names": list(self.chamber_names),
                "metrics": self.metrics}
        write_text_atomic(d / "design_mesh.json", json.dumps(_jsonable(meta), indent=2) + "\n")
        write_tet_mesh(d / "design_mesh.vtu", self.mesh,
                       cell_data={"kind": self.tet_kind.astype(np.int64), "group": self.tet_group})

    @classmethod
    def load(cls, directory: str | Path) -> DesignMesh:
        """Read what :meth:`save` wrote; a missing or inconsistent bundle is an InputError."""
        d = Path(directory)
        npz, meta_path = d / "design_mesh.npz", d / "design_mesh.json"
        for p in (npz, meta_path):
            if not p.is_file():
                raise InputError(f"{p}: no such file (not a design mesh directory?)")
        try:
            data = np.load(npz)
            meta = json.loads(meta_path.read_text())
            mesh = TetMesh(data["vertices"], data["tets"], data["region"])
            n_chambers = int(data["n_chambers"])
            n_targets = int(data["n_targets"])
            out = cls(mesh=mesh, tet_kind=data["tet_kind"].astype(np.int8),
                      tet_group=data["tet_group"].astype(np.int64),
                      n_groups=int(data["n_groups"]),
                      chamber_faces=tuple(data[f"chamber_faces_{i}"].astype(np.int64) for i in range(n_chambers)),
                      outer_faces=data["outer_faces"].astype(np.int64),
                      targets=tuple(data[f"target_{k}"] for k in range(n_targets)),
                      target_names=tuple(meta["target_names"]), chamber_names=tuple(meta["chamber_names"]),
                      group_kind=data["group_kind"].astype(np.int8), group_source=data["group_source"].astype(np.int64),
                      metrics=meta.get("metrics", {}))
        except (KeyError, ValueError, OSError) as exc:
            raise InputError(f"{d}: unreadable design mesh ({type(exc).__name__}: {exc})") from None
        if len(out.tet_kind) != mesh.n_tets or len(out.tet_group) != mesh.n_tets:
            raise InputError(f"{d}: design mesh arrays do not match its {mesh.n_tets} tets")
        return out


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    return value


def tet_quality(vertices: np.ndarray, tets: np.ndarray) -> dict[str, float]:
    """Minimum dihedral angle (degrees) and radius-edge ratio (circumradius / shortest edge)."""
    x = vertices[tets]
    # Face normals of the 4 faces; dihedral angle at each of the 6 edges.
    faces = TET_FACES
    n = np.cross(x[:, faces[:, 1]] - x[:, faces[:, 0]], x[:, faces[:, 2]] - x[:, faces[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=2), 1e-300)[:, :, None]
    pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    cos = np.stack([-np.einsum("ti,ti->t", n[:, a], n[:, b]) for a, b in pairs], axis=1)
    dihedral = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    edges = np.stack([np.linalg.norm(x[:, a] - x[:, b], axis=1) for a, b in pairs], axis=1)
    # Circumcentre from the linear system 2 (x_i - x_0) . c = |x_i|^2 - |x_0|^2.
    a = 2.0 * (x[:, 1:] - x[:, :1])
    rhs = (x[:, 1:] ** 2).sum(axis=2) - (x[:, :1] ** 2).sum(axis=2)
    center = np.linalg.solve(a, rhs[..., None])[..., 0]
    radius = np.linalg.norm(center - x[:, 0], axis=1)
    ratio = radius / edges.min(axis=1)
    min_dihedral = dihedral.min(axis=1)
    return {
        "min_dihedral_deg": float(min_dihedral.min()),
        "dihedral_p1_deg": float(np.percentile(min_dihedral, 1)),
        "share_min_dihedral_below_10deg": float(np.mean(min_dihedral < 10.0)),
        "max_dihedral_deg": float(dihedral.max()),
        "radius_edge_ratio_max": float(ratio.max()),
        "radius_edge_ratio_mean": float(ratio.mean()),
        "radius_edge_ratio_p99": float(np.percentile(ratio, 99)),
    }


def build_design_mesh(layout: Any, frame: FrameStructure, params: FrameParams | None = None,
                      max_volume: float | None = None) -> DesignMesh:
    """Re-tetrahedralize the object around chambers and the frame layer, and label the tets.

    Args:
        layout: a ChamberLayout (or an object with ``rest_vertices``, ``faces``, ``targets``,
            ``target_names``, ``tet_mesh``, ``tet_label``, ``chamber_surfaces``).
        frame: the FrameStructure built on the same layout.
        params: FrameParams (defaults to ``frame.params``).
        max_volume: optional upper bound on tet volume, m^3.
    """
    from ..mesh import tetrahedralize

    params = frame.params if params is None else params
    timings: dict[str, float] = {}
    outer_v = np.asarray(layout.rest_vertices, dtype=np.float64)
    outer_f = np.asarray(layout.faces, dtype=np.int64)
    if len(frame.chambers) != len(layout.chamber_surfaces):
        raise InputError(f"build_design_mesh: the frame has {len(frame.chambers)} chambers but the layout "
                         f"{len(layout.chamber_surfaces)}; build both from the same layout")
    # The frame stage's chamber surfaces (remeshed when surface_edge_length > 0) are the holes.
    chambers = [(ch.vertices, ch.faces) for ch in frame.chambers]

    t = time.perf_counter()
    regions = []
    for ch in frame.chambers:
        regions.append((ch.layer_outer[0], ch.layer_outer[1], REGION_LAYER))
        regions.append((ch.layer_inner[0], ch.layer_inner[1], REGION_GAP))
    # No boundary-tet splitting here: it serves the boundary-driven target solves of the first
    # mesh (Sec. 4.1); on this mesh the surface is free, and splitting a flat boundary tet only
    # makes four slivers (measured: 45 of the 66 tets under 5° on the coarse cylinder).
    mesh = tetrahedralize(outer_v, outer_f, holes=chambers, regions=regions, max_volume=max_volume, quality=True,
                          split_boundary_tets=False)
    timings["tetrahedralize_s"] = time.perf_counter() - t

    n_outer = len(outer_v)
    chamber_offsets = n_outer + np.cumsum([0] + [len(v) for v, _ in chambers])
    chamber_faces = tuple(f + chamber_offsets[i] for i, (_, f) in enumerate(chambers))

    t = time.perf_counter()
    centroid = mesh.vertices[mesh.tets].mean(axis=1)
    tet_group = np.full(mesh.n_tets, -1, dtype=np.int64)
    in_layer = np.flatnonzero(mesh.region == REGION_LAYER)
    tet_group[in_layer] = _group_layer_tets(centroid[in_layer], frame, params)
    timings["grouping_s"] = time.perf_counter() - t

    # Groups that received no tet cannot be material variables: renumber the others.
    counts = np.bincount(tet_group[tet_group >= 0], minlength=frame.n_groups)
    kept = np.flatnonzero(counts > 0)
    renumber = np.full(frame.n_groups, -1, dtype=np.int64)
    renumber[kept] = np.arange(len(kept))
    # Indexed where a group is set only: a frame of no group at all (a chamber too small for one
    # quad edge) leaves every layer tet soft, and the design then has pressures only.
    grouped = tet_group >= 0
    tet_group[grouped] = renumber[tet_group[grouped]]
    n_edge_groups = int(np.sum(frame.edge_group >= 0))
    group_kind = (kept >= n_edge_groups).astype(np.int8)
    edge_of_group = np.full(frame.n_groups, -1, dtype=np.int64)
    edge_of_group[frame.edge_group[frame.edge_group >= 0]] = np.flatnonzero(frame.edge_group >= 0)
    node_of_group = np.full(frame.n_groups, -1, dtype=np.int64)
    node_of_group[frame.node_group[frame.node_group >= 0]] = np.flatnonzero(frame.node_group >= 0)
    group_source = np.where(group_kind == 0, edge_of_group[kept], node_of_group[kept])

    t = time.perf_counter()
    first = layout.tet_mesh
    label = np.asarray(layout.tet_label)
    located = locate_points(first.vertices, first.tets, centroid)
    rigid = (located >= 0) & (label[np.maximum(located, 0)] == ChamberLabel.ALWAYS_RIGID)
    tet_kind = np.zeros(mesh.n_tets, dtype=np.int8)
    tet_kind[rigid] = KIND_RIGID
    tet_kind[tet_group >= 0] = KIND_FRAME  # frame wins: its material is optimized
    timings["rigid_transfer_s"] = time.perf_counter() - t

    quality = tet_quality(mesh.vertices, mesh.tets)
    width = _strut_widths(mesh, tet_group, group_kind, group_source, frame, params)
    boundary_vertices = np.unique(np.concatenate([outer_f.ravel(), *[f.ravel() for f in chamber_faces]]))
    table1 = {"vert": mesh.n_vertices, "tet": mesh.n_tets, "bvert": int(len(boundary_vertices)),
              "outer_vert": n_outer, "target": len(layout.targets), "chamber": len(chambers),
              "var_mat": int(len(kept))}
    metrics = {
        "table1": table1, "quality": quality, "strut_width": width,
        "n_frame_tets": int(np.sum(tet_kind == KIND_FRAME)), "n_rigid_tets": int(np.sum(tet_kind == KIND_RIGID)),
        "n_layer_tets": int(len(in_layer)), "frame_groups_without_tets": int(frame.n_groups - len(kept)),
        "timings": timings,
    }
    names = tuple(getattr(layout, "chamber_names", tuple(f"chamber_{i}" for i in range(len(chambers)))))
    return DesignMesh(mesh=mesh, tet_kind=tet_kind, tet_group=tet_group, n_groups=int(len(kept)),
                      chamber_faces=chamber_faces, outer_faces=outer_f,
                      targets=tuple(np.asarray(t_, dtype=np.float64) for t_ in layout.targets),
                      target_names=tuple(layout.target_names), chamber_names=names,
                      group_kind=group_kind, group_source=group_source.astype(np.int64), metrics=metrics)


def _edge_samples(frame: FrameStructure, params: FrameParams
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Dense points along every active edge's line, lifted to the layer's mid-surface.

    Returns points (s, 3), their unit normals (s, 3), edge id (s,), arc position (s,) m and the
    edge's arc length (s,) m.
    """
    trees = [cKDTree(ch.vertices) for ch in frame.chambers]
    step = params.thickness / 10.0
    pts, nrm, ids, pos, total = [], [], [], [], []
    for e in np.flatnonzero(frame.edge_group >= 0).tolist():
        line = frame.edge_polylines[e]
        seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        if cum[-1] <= 0:
            continue
        s = np.linspace(0.0, cum[-1], max(2, int(np.ceil(cum[-1] / step)) + 1))
        p = np.column_stack([np.interp(s, cum, line[:, k]) for k in range(3)])
        c = int(frame.edge_chamber[e])
        n = frame.chambers[c].normals[trees[c].query(p)[1]]
        pts.append(p + params.offset * n)
        nrm.append(n)
        ids.append(np.full(len(s), e))
        pos.append(s)
        total.append(np.full(len(s), cum[-1]))
    return np.vstack(pts), np.vstack(nrm), np.concatenate(ids), np.concatenate(pos), np.concatenate(total)


def _group_layer_tets(points: np.ndarray, frame: FrameStructure, params: FrameParams) -> np.ndarray:
    """Group id (or -1) of each layer tet from its centroid (see the module docstring).

    Distances to an edge's line are measured in the tangent plane (the layer is the strut's
    extent across), among the 16 nearest line samples.
    """
    group = np.full(len(points), -1, dtype=np.int64)
    if frame.n_groups == 0 or len(points) == 0:
        return group
    samples, sample_normal, sample_edge, sample_pos, sample_total = _edge_samples(frame, params)
    k = min(16, len(samples))
    _, candidate = cKDTree(samples).query(points, k=k)
    candidate = candidate.reshape(len(points), k)
    offset = points[:, None, :] - samples[candidate]
    normal = sample_normal[candidate]
    radial = np.einsum("pki,pki->pk", offset, normal)
    tangential = np.linalg.norm(offset - radial[..., None] * normal, axis=2)
    best = np.argmin(tangential, axis=1)
    nearest = candidate[np.arange(len(points)), best]
    distance = tangential[np.arange(len(points)), best]
    edge = sample_edge[nearest]
    pos = sample_pos[nearest]
    total = sample_total[nearest]
    margin = 0.5 * (1.0 - params.strut_length_factor) * total
    in_strut = (distance <= params.thickness / 2) & (pos >= margin) & (pos <= total - margin)
    group[in_strut] = frame.edge_group[edge[in_strut]]

    # Nodes: the convex hull of the end faces of the node's struts, in the node's tangent plane.
    active_nodes = np.flatnonzero(frame.node_group >= 0)
    if len(active_nodes) == 0:
        return group
    centers = frame.node_position[active_nodes]
    reach = max(float(np.linalg.norm(frame.node_hull_points[q] - frame.node_position[q], axis=1).max())
                for q in active_nodes.tolist() if len(frame.node_hull_points[q])) + params.thickness
    free = np.flatnonzero(group < 0)
    candidates = cKDTree(centers).query_ball_point(points[free], r=reach)
    pairs_tet = np.repeat(free, [len(c) for c in candidates])
    pairs_node = (np.concatenate([np.asarray(c, dtype=np.int64) for c in candidates]) if len(pairs_tet)
                  else np.zeros(0, dtype=np.int64))
    order = np.argsort(pairs_node, kind="stable")
    pairs_tet, pairs_node = pairs_tet[order], pairs_node[order]
    bounds = np.searchsorted(pairs_node, np.arange(len(active_nodes) + 1))
    for k_node, q in enumerate(active_nodes.tolist()):
        lo, hi = bounds[k_node], bounds[k_node + 1]
        hull_pts = frame.node_hull_points[q]
        if lo == hi or len(hull_pts) < 3:
            continue
        normal_q = frame.node_normal[q]
        u = np.cross(normal_q, [1.0, 0.0, 0.0])
        if np.linalg.norm(u) < 0.1:
            u = np.cross(normal_q, [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        basis = np.stack([u, np.cross(normal_q, u)], axis=1)
        origin = frame.node_position[q]
        try:
            hull = ConvexHull((hull_pts - origin) @ basis)
        except Exception:  # qhull refuses degenerate (collinear) point sets
            continue
        tets = pairs_tet[lo:hi]
        tets = tets[group[tets] < 0]
        if len(tets) == 0:
            continue
        x = (points[tets] - origin) @ basis
        inside = np.all(x @ hull.equations[:, :2].T + hull.equations[:, 2] <= 1e-12, axis=1)
        group[tets[inside]] = frame.node_group[q]
    return group


def _strut_widths(mesh: TetMesh, tet_group: np.ndarray, group_kind: np.ndarray, group_source: np.ndarray,
                  frame: FrameStructure, params: FrameParams) -> dict[str, float]:
    """Realized strut width: group volume / (strut length x layer thickness), compared to r."""
    from ..mesh import signed_tet_volumes

    volume = signed_tet_volumes(mesh.vertices, mesh.tets)
    strut = np.flatnonzero(group_kind == 0)
    if len(strut) == 0:
        return {}
    group_volume = np.bincount(tet_group[tet_group >= 0], weights=volume[tet_group >= 0], minlength=len(group_kind))
    edges = group_source[strut]
    length = params.strut_length_factor * frame.edge_arc_length[edges]
    width = group_volume[strut] / (length * params.thickness)
    return {"target_m": params.thickness, "mean_m": float(width.mean()), "std_m": float(width.std()),
            "p10_m": float(np.percentile(width, 10)), "p90_m": float(np.percentile(width, 90)),
            "mean_over_r": float(width.mean() / params.thickness)}


def write_frame_outputs(directory: str | Path, layout: Any, frame: FrameStructure, design: DesignMesh,
                        picture: bool = True) -> None:
    """Write frame.obj (mm), frame.json, the design mesh files and frame.png into ``directory``.

    The caller provides atomicity for the directory as a whole when it needs it (see
    :func:`run_frame_stage`); each file is written atomically.
    """
    from ..atomic import write_text_atomic
    from .frame.plot import plot_frame
    from .frame.structure import frame_summary

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    frame.write_obj(d / "frame.obj")
    summary = {"frame": frame_summary(frame), "design_mesh": design.metrics}
    write_text_atomic(d / "frame.json", json.dumps(_jsonable(summary), indent=2) + "\n")
    design.save(d)
    if picture:
        plot_frame(d / "frame.png", frame, np.asarray(layout.rest_vertices), np.asarray(layout.faces),
                   title=", ".join(getattr(layout, "target_names", ())))


def run_frame_stage(layout: Any, params: FrameParams, directory: str | Path | None = None,
                    picture: bool = True) -> tuple[FrameStructure, DesignMesh]:
    """Frame + design mesh for a chamber layout; with ``directory``, write all outputs atomically."""
    from ..atomic import atomic_directory
    from .frame.structure import build_frame_from_layout

    frame = build_frame_from_layout(layout, params)
    design = build_design_mesh(layout, frame, params)
    if directory is not None:
        with atomic_directory(directory) as staging:
            write_frame_outputs(staging, layout, frame, design, picture=picture)
    return frame, design
