"""The frame structure around the pneumatic chambers (paper Sec. 4.3).

Pipeline per chamber surface:

1. Principal Green strain directions per triangle, from the target whose (area-weighted)
   largest tangent eigenvalue on this chamber is largest, smoothed as a cross field where the
   strain is nearly isotropic (:mod:`pneu_ros.design.frame.field`).
2. A field-aligned quad layout with edge length ``l_e`` from two stripe patterns
   (:mod:`pneu_ros.design.frame.quads`): lines along the major direction and lines along the minor one.
   Edges spanning a T-junction (a crossing line ended) are split into in-band pieces, and
   where a chamber's frame edges still miss the targets the stripe spacing is fitted to the
   chamber (:func:`select_quad_layout`).
3. The layout is offset outwards (into the wall) by ``offset``. Each quad edge becomes a
   rectangular solid of square cross-section ``thickness`` x ``thickness`` and length
   ``strut_length_factor * l`` (``l`` the edge's length) centred on the edge; each quad vertex
   the convex hull of the end points of the struts around it. Edges and vertices whose wall
   is shared with another chamber or with an always-rigid region get no frame (the wall at a
   point of the chamber is taken to be shared when the other chamber is nearer than the outer
   surface, or when always-rigid material lies in the inner half of the wall), and nor do
   those where the wall is too thin to hold the
   strut clear of the outer surface.
4. The solids are united with manifold3d (exact, ``to_mesh64``) for ``frame.obj``; every
   triangle of the union keeps the id of the solid it came from.

Groups: active quad edges are groups ``0..E-1`` and active quad vertices ``E..E+N-1``; each
group is one material variable beta of the optimizer.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Sequence

import numpy as np

from ...config import check_ranges
from ...errors import InputError
from ...mesh.labels import ChamberLabel
from .field import SurfaceField, smooth_principal_field
from .geometry import frame_layer, smoothed_vertex_normals
from .quads import QuadLayout, extract_quad_layout, split_long_edges


@dataclass(frozen=True)
class FrameParams:
    """Parameters of the frame (paper Sec. 4.3 defaults). Lengths in m.

    Attributes:
        edge_length: expected quad edge length l_e (paper: 6 mm).
        thickness: wireframe thickness r, the side of the struts' square cross-section (1 mm).
        offset: outward offset of the quad mesh from the chamber surface (1.5 mm).
        strut_length_factor: strut length over quad edge length (0.8).
        isotropy_threshold: relative strain anisotropy |l1-l2|/(|l1|+|l2|) below which the
            strain directions are treated as ill-defined and smoothed over.
        field_fidelity: weight of the strain data against smoothness in the cross field.
        length_tolerance: relative edge-length band used for the reported share (0.3 = ±30 %).
        angle_target_deg: reported target for the mean edge/principal-direction angle (15°).
        length_share_target: reported target for the share of edges within the band (0.9).
        clearance: minimum gap between the frame and the outer surface or another chamber.
        normal_smoothing_iterations: one-ring averaging passes of the chamber normals that the
            quad vertices are offset along.
        surface_edge_length: the chamber surfaces are remeshed to this edge length before the
            frame is built and the design mesh is made (0 keeps them as given); the frame layer
            is ``thickness`` thick, so triangles of about 1.5 thicknesses give TetGen room for
            well-shaped tets.
        spacing_search: largest relative change of the stripe spacing tried per chamber when the
            layout at spacing ``edge_length`` misses the length or angle target on that chamber's
            frame edges (0 disables the search); see :func:`select_quad_layout`.
        spacing_search_step: relative step between the stripe spacings tried.
    """

    edge_length: float = 6e-3
    thickness: float = 1e-3
    offset: float = 1.5e-3
    strut_length_factor: float = 0.8
    isotropy_threshold: float = 0.1
    field_fidelity: float = 10.0
    length_tolerance: float = 0.3
    angle_target_deg: float = 15.0
    length_share_target: float = 0.9
    clearance: float = 1e-3
    normal_smoothing_iterations: int = 5
    surface_edge_length: float = 2e-3
    spacing_search: float = 0.2
    spacing_search_step: float = 0.05

    def __post_init__(self) -> None:
        check_ranges(self, "frame", positive=("edge_length", "thickness", "offset", "strut_length_factor",
                                              "isotropy_threshold", "field_fidelity", "length_tolerance"))
        if not self.strut_length_factor < 1:
            raise InputError(f"frame.strut_length_factor: must be < 1, got {self.strut_length_factor}")
        if not self.offset > self.thickness / 2:
            raise InputError(f"frame.offset: must exceed half the thickness ({self.thickness / 2} m) so the "
                             f"frame stays off the chamber, got {self.offset}")
        if self.normal_smoothing_iterations < 0:
            raise InputError(f"frame.normal_smoothing_iterations: must be >= 0, got {self.normal_smoothing_iterations}")
        if self.surface_edge_length < 0:
            raise InputError(f"frame.surface_edge_length: must be >= 0, got {self.surface_edge_length}")
        if self.clearance < 0:
            raise InputError(f"frame.clearance: must be >= 0, got {self.clearance}")
        if not 0 <= self.spacing_search < 1:
            raise InputError(f"frame.spacing_search: must be in [0, 1), got {self.spacing_search}")
        if not self.spacing_search_step > 0:
            raise InputError(f"frame.spacing_search_step: must be > 0, got {self.spacing_search_step}")


@dataclass(frozen=True)
class ChamberField:
    """The direction field and quad layout of one chamber surface (for pictures and metrics).

    ``normals`` (n, 3) are the smoothed vertex normals the quad vertices are offset along;
    ``layer_inner`` and ``layer_outer`` the ``(V, F)`` surfaces bounding the frame layer that
    the design mesh uses (offsets at ``offset -+ thickness / 2``).
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    field: SurfaceField
    layout: QuadLayout
    target: int
    layer_inner: tuple[np.ndarray, np.ndarray]
    layer_outer: tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True, eq=False)
class FrameStructure:
    """The frame: quad layouts of all chambers, their offset wireframe and its groups.

    Quad vertices ("nodes") and quad edges are numbered over all chambers.

    Attributes:
        params: the FrameParams used.
        chambers: per chamber surface, its :class:`ChamberField`.
        node_surface: (q, 3) float64, m, quad vertices on the chamber surfaces.
        node_normal: (q, 3) float64, outward chamber normal at each quad vertex.
        node_position: (q, 3) float64, m, offset quad vertices (strut axis end points).
        node_chamber: (q,) int64.
        edges: (e, 2) int64 node ids. edge_family: (e,) int8 (0 along major, 1 along minor).
        edge_chamber: (e,) int64. edge_length: (e,) float64, m, chord length between the
            *surface* quad vertices. edge_arc_length: (e,) float64, m, length on the surface.
        edge_angle_deg: (e,) float64, angle between the edge (chord) and the nearer principal
            direction of the (unsmoothed) strain at its middle. ``metrics["mean_angle_deg"]`` is
            its mean over frame edges where the strain is anisotropic (``edge_anisotropic``).
        edge_anisotropic: (e,) bool, whether the strain at the edge's middle is anisotropic
            (above the isotropy threshold), so that the raw principal direction is defined.
        edge_polylines: per edge, (k, 3) m, its line on the chamber surface.
        edge_group: (e,) int64, group id or -1 (no frame there). node_group: (q,) int64.
        n_groups: number of groups (material variables).
        strut_center, strut_axes, strut_half_extent: per edge (e, 3), (e, 3, 3) rows = (along,
            across, normal), (e, 3) half sizes; only meaningful where edge_group >= 0.
        node_hull_points: per node, (k, 3) m, the points whose convex hull is the node solid
            (empty for inactive nodes).
        union_vertices, union_faces: the united frame surface, m; union_face_group: (t,) int64
            group of the solid each triangle came from.
        metrics: summary numbers (angles, length share, counts, timings).
    """

    params: FrameParams
    chambers: tuple[ChamberField, ...]
    node_surface: np.ndarray
    node_normal: np.ndarray
    node_position: np.ndarray
    node_chamber: np.ndarray
    edges: np.ndarray
    edge_family: np.ndarray
    edge_chamber: np.ndarray
    edge_length: np.ndarray
    edge_arc_length: np.ndarray
    edge_angle_deg: np.ndarray
    edge_anisotropic: np.ndarray
    edge_polylines: tuple[np.ndarray, ...]
    edge_group: np.ndarray
    node_group: np.ndarray
    n_groups: int
    strut_center: np.ndarray
    strut_axes: np.ndarray
    strut_half_extent: np.ndarray
    node_hull_points: tuple[np.ndarray, ...]
    union_vertices: np.ndarray
    union_faces: np.ndarray
    union_face_group: np.ndarray
    metrics: dict[str, Any] = field(default_factory=dict)

    def write_obj(self, path: str | Path, units: str = "mm") -> None:
        """Write the united frame surface as OBJ with one ``g group_<id>`` block per solid."""
        from ...atomic import write_text_atomic
        from ...units import length_scale

        scale = length_scale(units)
        lines = [f"# pneu_ros frame structure, units {units}; groups are material variables"]
        lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in (self.union_vertices / scale).tolist()]
        order = np.argsort(self.union_face_group, kind="stable")
        current = None
        for t in order.tolist():
            g = int(self.union_face_group[t])
            if g != current:
                lines.append(f"g group_{g}")
                current = g
            a, b, c = (self.union_faces[t] + 1).tolist()
            lines.append(f"f {a} {b} {c}")
        write_text_atomic(path, "\n".join(lines) + "\n")


# Frame layer remeshes tried before a chamber's layer is refused, each with edges this much shorter.
LAYER_ATTEMPTS = 3
LAYER_EDGE_SHRINK = 0.75


def offset_normals(vertices: np.ndarray, faces: np.ndarray, params: FrameParams) -> np.ndarray:
    """The vertex normals that the quad vertices are offset along (smoothed)."""
    return smoothed_vertex_normals(vertices, faces, params.normal_smoothing_iterations)


def chamber_layer(vertices: np.ndarray, faces: np.ndarray, params: FrameParams, name: str
                  ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """The frame layer surfaces of one chamber, checked free of intersections with the chamber.

    Raises:
        RefusedError: TetGen's exact check finds the three surfaces intersecting.
    """
    from ...errors import RefusedError
    from ...mesh import check_no_self_intersection

    # Triangles no longer than twice the thinner of the layer and its gap to the chamber: longer
    # chords of one surface cut through the next (measured: r = 2 mm, gap 0.5 mm, 2 mm edges).
    gap = params.offset - params.thickness / 2
    edge = min(2.0 * gap, 2.0 * params.thickness)
    if params.surface_edge_length > 0:
        edge = min(edge, params.surface_edge_length)
    # Where the chamber is curved tightly (the top of a chamber under a rigid cap), a remeshed
    # layer triangle can still cut the next surface; finer triangles follow the level set closer
    # (the coarse heart, and the coarse four-chamber cylinder with chambers.max_tet_volume = 1e-8
    # and descriptor_margin = 0, were refused for one crossing triangle; with the retries both
    # frames are built).
    failure: InputError | None = None
    for attempt in range(LAYER_ATTEMPTS):
        inner, outer = frame_layer(vertices, faces, params.offset, params.thickness,
                                   edge * LAYER_EDGE_SHRINK ** attempt)
        combined_v = np.vstack([vertices, inner[0], outer[0]])
        combined_f = np.vstack([faces, inner[1] + len(vertices), outer[1] + len(vertices) + len(inner[0])])
        try:
            check_no_self_intersection(combined_v, combined_f, name)
        except InputError as exc:
            failure = exc
            continue
        return inner, outer
    retried = f", also with {LAYER_ATTEMPTS - 1} finer remeshes" if LAYER_ATTEMPTS > 1 else ""
    raise RefusedError(f"{name}: the frame layer surfaces at {(params.offset - params.thickness / 2) * 1e3:g} "
                       f"and {(params.offset + params.thickness / 2) * 1e3:g} mm intersect the chamber or "
                       f"each other{retried} ({failure})")


def check_room_for_layers(chamber_surfaces: Sequence[tuple[np.ndarray, np.ndarray]],
                          outer_vertices: np.ndarray, outer_faces: np.ndarray, params: FrameParams) -> None:
    """Refuse walls too thin for the frame layers: each chamber's layer reaches
    ``offset + thickness / 2`` into its wall, so a chamber needs more than that to the outer
    surface and more than twice that to its neighbours (else the layers cross, and TetGen
    refuses the design mesh as self-intersecting, a message that names neither cause nor fix).

    Raises:
        RefusedError: naming the chambers, the gap in mm and the wall thickness that would do.
    """
    from ...errors import RefusedError
    from ...mesh import point_surface_distance

    reach = params.offset + params.thickness / 2
    for i, (points, _) in enumerate(chamber_surfaces):
        gap = float(point_surface_distance(points, outer_vertices, outer_faces).min())
        if gap <= reach:
            raise RefusedError(f"chamber {i} is {gap * 1e3:.2f} mm from the outer surface, but its frame "
                               f"layer reaches {reach * 1e3:g} mm into the wall (frame.offset + frame.thickness / 2): "
                               f"set chambers.wall_thickness above {reach * 1e3:g} mm, or a smaller frame.offset or "
                               f"frame.thickness")
        for j in range(i + 1, len(chamber_surfaces)):
            gap = float(point_surface_distance(points, *chamber_surfaces[j]).min())
            if gap <= 2 * reach:
                raise RefusedError(f"chambers {i} and {j} are {gap * 1e3:.2f} mm apart, but each one's frame "
                                   f"layer reaches {reach * 1e3:g} mm into the wall (frame.offset + frame.thickness "
                                   f"/ 2), so the layers would cross: set chambers.wall_thickness above "
                                   f"{2 * reach * 1e3:g} mm, or a smaller frame.offset or frame.thickness")


def build_frame(chamber_surfaces: Sequence[tuple[np.ndarray, np.ndarray]],
                strain_directions: Sequence[np.ndarray],
                strain_eigenvalues: Sequence[np.ndarray],
                outer_vertices: np.ndarray, outer_faces: np.ndarray,
                rigid_points: np.ndarray | None = None,
                params: FrameParams = FrameParams(),
                chamber_targets: Sequence[int] | None = None) -> FrameStructure:
    """Build the frame around every chamber.

    Args:
        chamber_surfaces: per chamber, ``(V (n, 3) m, F (f, 3))`` closed outward surface.
        strain_directions: per chamber, (f, 3) major principal Green strain direction per face.
        strain_eigenvalues: per chamber, (f, 2) tangent Green strain eigenvalues (major, minor).
        outer_vertices, outer_faces: the object's outer surface, m.
        rigid_points: (r, 3) m, points sampling the always-rigid region (for example the
            centroids of its tets); walls nearer to them than to the outer surface get no frame.
        params: FrameParams.
        chamber_targets: per chamber, the target the directions came from (reported only).
    """
    n_chambers = len(chamber_surfaces)
    if n_chambers == 0:
        raise InputError("chamber layout: no chambers, so there is nothing to build a frame around")
    if not (len(strain_directions) == len(strain_eigenvalues) == n_chambers):
        raise InputError(f"build_frame: {n_chambers} chamber surfaces but {len(strain_directions)} direction and "
                         f"{len(strain_eigenvalues)} eigenvalue arrays")
    check_room_for_layers(chamber_surfaces, outer_vertices, outer_faces, params)
    timings: dict[str, float] = {}
    deviations: list[float] = []
    t0 = time.perf_counter()
    surfaces: list[tuple[np.ndarray, np.ndarray, SurfaceField]] = []
    per_chamber = zip(chamber_surfaces, strain_directions, strain_eigenvalues, strict=True)
    for c, ((cv, cf), major, ev) in enumerate(per_chamber):
        cv = np.asarray(cv, dtype=np.float64)
        cf = np.asarray(cf, dtype=np.int64)
        major = np.asarray(major, dtype=np.float64)
        ev = np.asarray(ev, dtype=np.float64)
        if major.shape != (len(cf), 3) or ev.shape != (len(cf), 2):
            raise InputError(f"chamber {c}: strain directions {major.shape} / eigenvalues {ev.shape} do not match "
                             f"its {len(cf)} faces (expected ({len(cf)}, 3) and ({len(cf)}, 2))")
        if params.surface_edge_length > 0:
            cv, cf, major, ev, deviation = _remesh_with_data(cv, cf, major, ev, params.surface_edge_length)
            deviations.append(deviation)
        surface_field = smooth_principal_field(cv, cf, major, ev, params.isotropy_threshold, params.field_fidelity)
        surfaces.append((cv, cf, surface_field))
    outer_v = np.asarray(outer_vertices, dtype=np.float64)
    outer_f = np.asarray(outer_faces, dtype=np.int64)
    rigid = None if rigid_points is None else np.asarray(rigid_points, dtype=np.float64).reshape(-1, 3)
    # The wall rules need every chamber's (remeshed) surface, so the layouts come second.
    walls = WallRules(outer_v, outer_f, [(cv, cf) for cv, cf, _ in surfaces], rigid, params)
    chambers: list[ChamberField] = []
    searches: list[dict[str, Any]] = []
    for c, (cv, cf, surface_field) in enumerate(surfaces):
        layout, search = select_quad_layout(cv, cf, surface_field, c, walls, params)
        searches.append(search)
        target = -1 if chamber_targets is None else int(chamber_targets[c])
        normals = offset_normals(cv, cf, params)
        inner, outer = chamber_layer(cv, cf, params, f"chamber {c}")
        chambers.append(ChamberField(cv, cf, normals, surface_field, layout, target, inner, outer))
    timings["field_and_quads_s"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    frame = _assemble(chambers, walls, params, timings)
    timings["wireframe_s"] = time.perf_counter() - t1
    frame.metrics["timings"] = timings
    frame.metrics["remesh_max_deviation_m"] = deviations
    frame.metrics["stripe_spacing_factor"] = [sr["factor"] for sr in searches]
    frame.metrics["spacing_search"] = searches
    return frame


class WallRules:
    """Where a chamber's wall may carry frame (step 3 of the module docstring).

    A point of chamber ``c`` is allowed when the outer surface is at least
    ``offset + thickness / 2 + clearance`` away, no other chamber is nearer than the outer
    surface, and no always-rigid sample lies in the inner half of the wall. The surfaces are
    wrapped once so that the layout search can classify many candidate layouts cheaply.
    """

    def __init__(self, outer_vertices: np.ndarray, outer_faces: np.ndarray,
                 chamber_surfaces: Sequence[tuple[np.ndarray, np.ndarray]], rigid_points: np.ndarray | None,
                 params: FrameParams) -> None:
        import trimesh
        from scipy.spatial import cKDTree

        self._outer = trimesh.Trimesh(outer_vertices, outer_faces, process=False)
        self._chambers = [trimesh.Trimesh(v, f, process=False) for v, f in chamber_surfaces]
        self._rigid = cKDTree(rigid_points) if rigid_points is not None and len(rigid_points) else None
        self._params = params

    @staticmethod
    def _distance(mesh: Any, points: np.ndarray) -> np.ndarray:
        import trimesh

        if len(points) == 0:
            return np.zeros(0)
        _, distance, _ = trimesh.proximity.closest_point(mesh, np.asarray(points, dtype=np.float64))
        return np.asarray(distance, dtype=np.float64)

    def allows(self, points: np.ndarray, chamber_of: np.ndarray) -> np.ndarray:
        """(p,) bool for points (p, 3) m on the chambers ``chamber_of`` (p,) int."""
        params = self._params
        d_outer = self._distance(self._outer, points)
        allowed = d_outer >= params.offset + params.thickness / 2 + params.clearance
        for c in np.unique(chamber_of).tolist():
            mine = chamber_of == c
            for k, other in enumerate(self._chambers):
                if k != c:
                    allowed[mine] &= self._distance(other, points[mine]) >= d_outer[mine]
        if self._rigid is not None:
            # The wall is "between the chamber and a rigid region" when rigid material fills its
            # inner half; a rigid skin at the outer surface (rigid boundary facets) leaves it alone.
            d_rigid = self._rigid.query(points)[0]
            allowed &= d_rigid >= 0.5 * d_outer
        return allowed


def edge_midpoints(layout: QuadLayout) -> np.ndarray:
    """(e, 3) m, the middle station of each quad edge's line on the surface."""
    return np.array([p[len(p) // 2] for p in layout.edge_polylines]).reshape(-1, 3)


def frame_edge_mask(layout: QuadLayout, chamber: int, walls: WallRules) -> np.ndarray:
    """(e,) bool, the quad edges that carry a strut: both ends and the middle on a frame wall."""
    node_ok = walls.allows(layout.vertices, np.full(len(layout.vertices), chamber, dtype=np.int64))
    mid_ok = walls.allows(edge_midpoints(layout), np.full(len(layout.edges), chamber, dtype=np.int64))
    return node_ok[layout.edges[:, 0]] & node_ok[layout.edges[:, 1]] & mid_ok


def edge_angles(layout: QuadLayout, fld: SurfaceField, isotropy_threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Per quad edge, the angle (deg) between its chord and the nearer raw principal direction at
    its middle, and whether the strain there is anisotropic (so that the angle is defined)."""
    d = layout.vertices[layout.edges[:, 1]] - layout.vertices[layout.edges[:, 0]]
    d /= np.maximum(np.linalg.norm(d, axis=1), 1e-300)[:, None]
    mf = layout.edge_mid_face
    raw_major = fld.raw_major[mf]
    raw_minor = np.cross(fld.face_normals[mf], raw_major)
    cosine = np.maximum(np.abs(np.einsum("ij,ij->i", d, raw_major)), np.abs(np.einsum("ij,ij->i", d, raw_minor)))
    return np.degrees(np.arccos(np.clip(cosine, 0.0, 1.0))), fld.anisotropy[mf] >= isotropy_threshold


def select_quad_layout(vertices: np.ndarray, faces: np.ndarray, fld: SurfaceField, chamber: int, walls: WallRules,
                       params: FrameParams) -> tuple[QuadLayout, dict[str, Any]]:
    """The quad layout of one chamber, with the stripe spacing fitted to the chamber if needed.

    The stripe pattern realizes its lines at a spacing close to, but not equal to, the one asked
    for: on a small closed chamber the lines bunch up between the singularities, and where a
    frame-free wall (towards a rigid region or another chamber) cuts the layout, a whole chamber's
    frame may be a dozen edges, so one line more or less across the frame part decides the length
    share. The layout at spacing ``l_e`` is kept when its frame edges (those that carry a strut,
    as :func:`frame_edge_mask`) meet both targets (share within ``±length_tolerance`` of ``l_e``
    and mean angle). Otherwise spacings ``l_e (1 + k step)``, ``|k step| <= spacing_search``, are
    tried nearest first, and the first meeting both targets is taken, or else the one with the
    largest share. Edge lengths are always measured against ``l_e`` itself. A chamber without
    frame edges is judged on all its quad edges.

    Returns:
        The layout and a record ``{"factor", "share", "angle_deg", "n_measured", "tried"}``: the
        chosen stripe spacing over ``l_e``, its length share and mean angle over its
        ``n_measured`` edges, and ``tried``, the same figures for every candidate in the order
        tried (the chosen one last).
    """
    n = int(round(params.spacing_search / params.spacing_search_step + 1e-9))
    factors = [1.0] + [round(1.0 + sign * k * params.spacing_search_step, 12) for k in range(1, n + 1)
                       for sign in (-1, 1)]
    best: tuple[tuple[float, ...], QuadLayout, dict[str, Any]] | None = None
    requested: QuadLayout | None = None
    tried: list[dict[str, Any]] = []
    for factor in factors:
        try:
            layout = extract_quad_layout(vertices, faces, fld.major, fld.minor, fld.face_normals,
                                         params.edge_length * factor)
        except InputError:
            if factor == 1.0:
                raise
            continue  # a failed eigen-solve at another spacing only removes that candidate
        layout = split_long_edges(layout, vertices, faces, params.edge_length, params.length_tolerance)
        if factor == 1.0:
            requested = layout
        if len(layout.edges) == 0:
            continue
        measured = frame_edge_mask(layout, chamber, walls)
        if not np.any(measured):
            measured = np.ones(len(layout.edges), dtype=bool)
        chord = np.linalg.norm(layout.vertices[layout.edges[:, 1]] - layout.vertices[layout.edges[:, 0]], axis=1)
        share = float(np.mean(np.abs(chord[measured] / params.edge_length - 1.0) <= params.length_tolerance))
        angle, anisotropic = edge_angles(layout, fld, params.isotropy_threshold)
        angled = measured & anisotropic
        mean_angle = float(angle[angled].mean()) if np.any(angled) else 0.0
        record = {"factor": factor, "share": share, "angle_deg": mean_angle, "n_measured": int(measured.sum())}
        tried.append(record)
        meets = share >= params.length_share_target and mean_angle <= params.angle_target_deg
        if meets:
            return layout, {**record, "tried": tried}
        key = (float(mean_angle <= params.angle_target_deg), share)
        if best is None or key > best[0]:
            best = (key, layout, record)
    if best is None:
        # No candidate has edges (a chamber smaller than l_e): keep the requested, empty layout;
        # the frame as a whole refuses only when no chamber has any edges.
        assert requested is not None
        return requested, {"factor": 1.0, "share": float("nan"), "angle_deg": float("nan"), "n_measured": 0,
                           "tried": tried}
    return best[1], {**best[2], "tried": tried}


def _remesh_with_data(vertices: np.ndarray, faces: np.ndarray, major: np.ndarray, eigenvalues: np.ndarray,
                      edge_length: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Remesh a chamber surface and carry the per-face strain data over by nearest face."""
    import igl

    from .geometry import remesh_uniform

    new_v, new_f, deviation = remesh_uniform(vertices, faces, edge_length)
    _, nearest, _ = igl.point_mesh_squared_distance(new_v[new_f].mean(axis=1), vertices, faces)
    nearest = np.asarray(nearest, dtype=np.int64)
    return new_v, new_f, major[nearest], eigenvalues[nearest], deviation


def build_frame_from_layout(layout: Any, params: FrameParams = FrameParams()) -> FrameStructure:
    """Build the frame from a :class:`~pneu_ros.design.chambers.ChamberLayout`.

    Each chamber's frame follows the principal strain directions the chamber stage stored for
    it (``chamber_strain_directions``, from the target with the largest principal strains).
    """
    labels = np.asarray(layout.tet_label)
    mesh = layout.tet_mesh
    always_rigid = labels == ChamberLabel.ALWAYS_RIGID
    rigid = mesh.vertices[mesh.tets[always_rigid]].mean(axis=1) if np.any(always_rigid) else None
    return build_frame(layout.chamber_surfaces, [d[:, 0] for d in layout.chamber_strain_directions],
                       list(layout.chamber_strain_eigenvalues), layout.rest_vertices, layout.faces,
                       rigid_points=rigid, params=params, chamber_targets=list(layout.chamber_strain_targets))


def _assemble(chambers: list[ChamberField], walls: WallRules, params: FrameParams,
              timings: dict[str, float]) -> FrameStructure:
    node_surface, node_normal, node_chamber = [], [], []
    edges, edge_family, edge_chamber, arc, angle, anisotropic = [], [], [], [], [], []
    polylines: list[np.ndarray] = []
    base = 0
    for c, ch in enumerate(chambers):
        lay = ch.layout
        fld = ch.field
        vn = ch.normals
        # Normal at a quad vertex: the smooth (interpolated) normal of its face.
        fn = vn[ch.faces[lay.vertex_face]].mean(axis=1)
        fn /= np.linalg.norm(fn, axis=1)[:, None]
        node_surface.append(lay.vertices)
        node_normal.append(fn)
        node_chamber.append(np.full(len(lay.vertices), c, dtype=np.int64))
        edges.append(lay.edges + base)
        edge_family.append(lay.edge_family)
        edge_chamber.append(np.full(len(lay.edges), c, dtype=np.int64))
        arc.append(lay.edge_arc_length)
        polylines.extend(lay.edge_polylines)
        edge_angle, edge_aniso = edge_angles(lay, fld, params.isotropy_threshold)
        angle.append(edge_angle)
        anisotropic.append(edge_aniso)
        base += len(lay.vertices)
    node_surface_a = np.vstack(node_surface) if base else np.zeros((0, 3))
    node_normal_a = np.vstack(node_normal) if base else np.zeros((0, 3))
    node_chamber_a = np.concatenate(node_chamber)
    edges_a = np.vstack(edges).astype(np.int64)
    edge_family_a = np.concatenate(edge_family).astype(np.int8)
    edge_chamber_a = np.concatenate(edge_chamber)
    arc_a = np.concatenate(arc)
    angle_a = np.concatenate(angle)
    anisotropic_a = np.concatenate(anisotropic)
    if len(edges_a) == 0:
        raise InputError("frame: the quad layout has no edges (chambers smaller than the edge length "
                         f"{params.edge_length * 1e3:g} mm?)")
    node_position = node_surface_a + params.offset * node_normal_a
    chord = np.linalg.norm(node_surface_a[edges_a[:, 1]] - node_surface_a[edges_a[:, 0]], axis=1)

    # Where the frame goes: wall shared with another chamber or a rigid region, or too thin.
    t = time.perf_counter()
    node_active = walls.allows(node_surface_a, node_chamber_a)
    mid = np.array([p[len(p) // 2] for p in polylines])
    mid_active = walls.allows(mid, edge_chamber_a)
    edge_active = node_active[edges_a[:, 0]] & node_active[edges_a[:, 1]] & mid_active
    # A node carries a hull only where at least one of its struts exists.
    touched = np.zeros(len(node_surface_a), dtype=bool)
    touched[edges_a[edge_active].ravel()] = True
    node_active &= touched
    timings["wall_classification_s"] = time.perf_counter() - t

    n_edge_groups = int(edge_active.sum())
    edge_group = np.full(len(edges_a), -1, dtype=np.int64)
    edge_group[edge_active] = np.arange(n_edge_groups)
    node_group = np.full(len(node_surface_a), -1, dtype=np.int64)
    node_group[node_active] = n_edge_groups + np.arange(int(node_active.sum()))
    n_groups = n_edge_groups + int(node_active.sum())

    center, axes, half, end_points = _strut_boxes(node_position, node_normal_a, edges_a, params)
    hull_points = _node_hull_points(len(node_surface_a), edges_a, edge_active, node_active, end_points)
    t = time.perf_counter()
    union_v, union_f, union_g = _unite(center, axes, half, edge_group, hull_points, node_group)
    timings["union_s"] = time.perf_counter() - t

    tol = params.length_tolerance
    in_band = np.abs(chord / params.edge_length - 1.0) <= tol
    # The figures are about *frame* edges (those that carry a strut); the quad edges on
    # walls without frame (shared with another chamber or a rigid region) are reported apart.
    measured = edge_active & anisotropic_a
    metrics: dict[str, Any] = {
        "n_chambers": len(chambers),
        "n_quad_vertices": int(len(node_surface_a)),
        "n_quad_edges": int(len(edges_a)),
        "n_frame_edges": n_edge_groups,
        "n_frame_nodes": int(node_active.sum()),
        "n_groups": n_groups,
        "mean_angle_deg": float(angle_a[measured].mean()) if np.any(measured) else float("nan"),
        "length_share_within_tolerance": float(in_band[edge_active].mean()) if n_edge_groups else float("nan"),
        "mean_angle_deg_all_quad_edges": (float(angle_a[anisotropic_a].mean()) if np.any(anisotropic_a)
                                          else float("nan")),
        "length_share_within_tolerance_all_quad_edges": float(in_band.mean()),
        "share_frame_edges_anisotropic": float(anisotropic_a[edge_active].mean()) if n_edge_groups else float("nan"),
        "edge_length_mean_m": float(chord.mean()),
        "edge_length_percentiles_m": {str(p): float(np.percentile(chord, p)) for p in (5, 25, 50, 75, 95)},
        "chamber_targets": [ch.target for ch in chambers],
        "angle_target_deg": params.angle_target_deg,
        "length_share_target": params.length_share_target,
    }
    return FrameStructure(
        params=params, chambers=tuple(chambers), node_surface=node_surface_a, node_normal=node_normal_a,
        node_position=node_position, node_chamber=node_chamber_a, edges=edges_a, edge_family=edge_family_a,
        edge_chamber=edge_chamber_a, edge_length=chord, edge_arc_length=arc_a, edge_angle_deg=angle_a,
        edge_anisotropic=anisotropic_a, edge_polylines=tuple(polylines), edge_group=edge_group,
        node_group=node_group, n_groups=n_groups, strut_center=center, strut_axes=axes, strut_half_extent=half,
        node_hull_points=hull_points, union_vertices=union_v, union_faces=union_f, union_face_group=union_g,
        metrics=metrics)


def _strut_boxes(node_position: np.ndarray, node_normal: np.ndarray, edges: np.ndarray, params: FrameParams
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Oriented boxes of the struts and their 8 corner points ``(e, 2, 4, 3)`` (end 0 / end 1)."""
    a = node_position[edges[:, 0]]
    b = node_position[edges[:, 1]]
    along = b - a
    length = np.linalg.norm(along, axis=1)
    along /= np.maximum(length, 1e-300)[:, None]
    normal = node_normal[edges[:, 0]] + node_normal[edges[:, 1]]
    normal -= np.einsum("ij,ij->i", normal, along)[:, None] * along
    normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]
    across = np.cross(normal, along)
    center = 0.5 * (a + b)
    axes = np.stack([along, across, normal], axis=1)
    half = np.stack([0.5 * params.strut_length_factor * length,
                     np.full(len(edges), 0.5 * params.thickness), np.full(len(edges), 0.5 * params.thickness)], axis=1)
    signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64)
    corners = np.empty((len(edges), 2, 4, 3))
    for end, s_along in enumerate((-1.0, 1.0)):
        corners[:, end] = (center[:, None, :] + (s_along * half[:, 0])[:, None, None] * along[:, None, :]
                           + (signs[None, :, 0] * half[:, 1:2])[:, :, None] * across[:, None, :]
                           + (signs[None, :, 1] * half[:, 2:3])[:, :, None] * normal[:, None, :])
    return center, axes, half, corners


def _node_hull_points(n_nodes: int, edges: np.ndarray, edge_active: np.ndarray, node_active: np.ndarray,
                      end_points: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per node, the end-face corners of its active struts (the points of its convex hull)."""
    collected: list[list[np.ndarray]] = [[] for _ in range(n_nodes)]
    for e in np.flatnonzero(edge_active).tolist():
        collected[int(edges[e, 0])].append(end_points[e, 0])
        collected[int(edges[e, 1])].append(end_points[e, 1])
    out = []
    for q in range(n_nodes):
        if node_active[q] and collected[q]:
            out.append(np.vstack(collected[q]))
        else:
            out.append(np.zeros((0, 3)))
    return tuple(out)


def _unite(center: np.ndarray, axes: np.ndarray, half: np.ndarray, edge_group: np.ndarray,
           hull_points: tuple[np.ndarray, ...], node_group: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Union of all strut boxes and node hulls with manifold3d; per triangle the source group."""
    import manifold3d

    solids = []
    group_of_id: dict[int, int] = {}
    for e in np.flatnonzero(edge_group >= 0).tolist():
        size = 2.0 * half[e]
        transform = np.zeros((3, 4))
        transform[:, :3] = axes[e].T
        transform[:, 3] = center[e] - axes[e].T @ (size / 2)
        box = manifold3d.Manifold.cube(tuple(size.tolist())).transform(transform.tolist()).as_original()
        group_of_id[box.original_id()] = int(edge_group[e])
        solids.append(box)
    for q, points in enumerate(hull_points):
        if node_group[q] < 0 or len(points) < 4:
            continue
        hull = manifold3d.Manifold.hull_points(points.tolist())
        if hull.is_empty() or hull.volume() <= 0:
            continue
        hull = hull.as_original()
        group_of_id[hull.original_id()] = int(node_group[q])
        solids.append(hull)
    if not solids:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64)
    union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add)
    mesh = union.to_mesh64()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64)
    run_index = np.asarray(mesh.run_index, dtype=np.int64) // 3
    run_id = np.asarray(mesh.run_original_id, dtype=np.int64)
    face_group = np.full(len(faces), -1, dtype=np.int64)
    for k, oid in enumerate(run_id.tolist()):
        face_group[run_index[k]:run_index[k + 1]] = group_of_id.get(int(oid), -1)
    return vertices, faces, face_group


def frame_summary(frame: FrameStructure) -> dict[str, Any]:
    """JSON-ready metrics of a frame (lengths in m, angles in degrees)."""
    out = dict(frame.metrics)
    out["params"] = dataclasses.asdict(frame.params)
    return json.loads(json.dumps(out))
