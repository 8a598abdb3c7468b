"""The working surface: the user's surface at a resolution the simulation can carry.

Surfaces from scanners and modellers come with anything from 500 to 200,000 vertices and very
uneven triangles. The design simulates on a working surface instead: an isotropic remesh of
the rest surface (MeshLab's explicit isotropic remeshing through pymeshlab), with every target
carried across by barycentric mapping (each working vertex keeps the triangle and barycentric
coordinates of its closest point on the rest surface, and takes the same combination of that
triangle's target positions). A surface within the limits is kept unchanged.

How far the working surface lies from the user's is measured both ways (a symmetric Hausdorff
distance over the vertices of each, by libigl's AABB point-to-mesh distance) and reported; the
edge length is shortened until that distance is within ``max_deviation``, the printer's
resolution, or the vertex budget is spent.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from .validate import triangle_areas


@dataclasses.dataclass(frozen=True)
class WorkingSurfaceParams:
    """Section ``surface:`` of config/design.yaml (lengths in m).

    Attributes:
        max_vertices: a surface with more vertices is remeshed down to about this many.
        max_aspect_ratio: a surface where more than ``max_bad_share`` of the triangles have a
            longest-edge to shortest-altitude ratio above this is remeshed (at its own size).
        max_bad_share: see ``max_aspect_ratio``.
        edge_length: > 0: always remesh to this target edge length (m); 0: automatic.
        max_deviation: the working surface may lie at most this far from the user's (m): the
            edge length is shortened (by ``refine_factor``, at most ``max_refinements`` times)
            until it does.
        iterations: remeshing iterations (split, collapse, flip, smooth, reproject).
        feature_angle_deg: an edge whose faces meet at more than this dihedral angle (degrees)
            is a feature the remesh keeps in place.
    """

    max_vertices: int = 12_000
    max_aspect_ratio: float = 20.0
    max_bad_share: float = 0.01
    edge_length: float = 0.0
    max_deviation: float = 1e-4
    refine_factor: float = 0.75
    max_refinements: int = 4
    iterations: int = 6
    feature_angle_deg: float = 60.0

    def __post_init__(self) -> None:
        from ..config import check_ranges

        check_ranges(self, "surface", positive=("max_aspect_ratio", "max_deviation"), at_least_one=("iterations",),
                     non_negative=("edge_length", "max_refinements", "max_bad_share"))
        if self.max_vertices < 100:
            raise InputError(f"surface.max_vertices: must be >= 100, got {self.max_vertices}")
        if not self.max_bad_share <= 1:
            raise InputError(f"surface.max_bad_share: must lie in [0, 1], got {self.max_bad_share}")
        if not 0 < self.refine_factor < 1:
            raise InputError(f"surface.refine_factor: must lie in (0, 1), got {self.refine_factor}")
        if not 0 < self.feature_angle_deg < 180:
            raise InputError(f"surface.feature_angle_deg: must lie in (0, 180), got {self.feature_angle_deg}")


@dataclasses.dataclass(frozen=True)
class WorkingSurface:
    """The surface the design simulates on.

    Attributes:
        vertices: ``(n, 3)`` m rest positions; ``faces (f, 3)``.
        targets: K arrays ``(n, 3)`` m.
        remeshed: False when the user's surface was kept as it is.
        edge_length: target edge length of the remesh, m (NaN when kept).
        deviation: symmetric Hausdorff distance to the user's rest surface, m (0 when kept).
        reason: why it was remeshed ("" when kept).
        within_tolerance: the deviation is within ``max_deviation``.
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    targets: tuple[NDArray[np.float64], ...]
    remeshed: bool
    edge_length: float
    deviation: float
    reason: str
    within_tolerance: bool = True

    def summary(self, n_user_vertices: int) -> str:
        if not self.remeshed:
            return f"working surface: the input as it is ({len(self.vertices)} vertices)"
        return (f"working surface: remeshed {n_user_vertices} -> {len(self.vertices)} vertices ({self.reason}; "
                f"edge {self.edge_length * 1e3:.2f} mm), at most {self.deviation * 1e3:.3f} mm from the input"
                + ("" if self.within_tolerance else " (more than surface.max_deviation: raise surface.max_vertices "
                                                    "or set surface.edge_length to follow the input closer)"))


def triangle_aspect_ratios(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> NDArray[np.float64]:
    """``(f,)`` longest edge / shortest altitude per triangle (sqrt(3)/2 ... for equilateral: 1.15)."""
    corners = vertices[faces]
    edges = np.linalg.norm(corners[:, [1, 2, 0]] - corners, axis=2)
    double_area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    longest = edges.max(axis=1)
    shortest_altitude = double_area / np.maximum(longest, 1e-300)
    return longest / np.maximum(shortest_altitude, 1e-300)


def _remesh(vertices: NDArray[np.float64], faces: NDArray[np.int64], edge_length: float,
            params: WorkingSurfaceParams) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    import pymeshlab

    # pymeshlab works in the mesh's own units; millimetres keep its absolute tolerances sane.
    # checksurfdist refuses collapses and flips that leave the input by more than half the
    # allowed deviation (measured on the figure of the corpus: 0.28 mm without, 0.08-0.09 mm with
    # it, at the same 1.35 mm edge). The feature angle keeps creases, such as where an ear meets
    # the head: the corpus's eared head lies 0.126 mm from its input with 60 degrees, 0.096 mm
    # with 45 and 0.078 mm with 30, at the same vertex count (the figure in metres 0.108 ->
    # 0.094 mm; the figure, the fish and the 50k-vertex figure change by under 0.003 mm). 60 is
    # kept as the default: at 30-50 the eared head's always-rigid region comes out another way
    # (docs/input.md, "Working surface").
    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(vertices * 1e3, faces))
    meshes.meshing_isotropic_explicit_remeshing(targetlen=pymeshlab.PureValue(edge_length * 1e3),
                                                iterations=params.iterations, reprojectflag=True,
                                                featuredeg=params.feature_angle_deg, checksurfdist=True,
                                                maxsurfdist=pymeshlab.PureValue(0.5 * params.max_deviation * 1e3))
    mesh = meshes.current_mesh()
    return np.asarray(mesh.vertex_matrix(), dtype=np.float64) * 1e-3, np.asarray(mesh.face_matrix(), dtype=np.int64)


def _closest(points: NDArray[np.float64], vertices: NDArray[np.float64], faces: NDArray[np.int64]
             ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """``(distance (k,), triangle (k,), barycentric (k, 3))`` of each point's closest surface point."""
    import igl

    squared, triangle, closest = igl.point_mesh_squared_distance(points, vertices, faces)
    triangle = np.asarray(triangle, dtype=np.int64).reshape(-1)
    a, b, c = (vertices[faces[triangle, k]] for k in range(3))
    # Barycentric coordinates of the closest point in its triangle (least squares in the plane).
    v0, v1, v2 = b - a, c - a, closest - a
    d00, d01, d11 = np.einsum("ij,ij->i", v0, v0), np.einsum("ij,ij->i", v0, v1), np.einsum("ij,ij->i", v1, v1)
    d20, d21 = np.einsum("ij,ij->i", v2, v0), np.einsum("ij,ij->i", v2, v1)
    denominator = np.maximum(d00 * d11 - d01 * d01, 1e-300)
    w1 = (d11 * d20 - d01 * d21) / denominator
    w2 = (d00 * d21 - d01 * d20) / denominator
    weights = np.clip(np.column_stack([1.0 - w1 - w2, w1, w2]), 0.0, 1.0)
    weights /= weights.sum(axis=1, keepdims=True)
    return np.sqrt(np.maximum(np.asarray(squared).reshape(-1), 0.0)), triangle, weights


def working_surface(rest: NDArray[np.float64], faces: NDArray[np.int64], targets: Sequence[NDArray[np.float64]],
                    params: WorkingSurfaceParams = WorkingSurfaceParams()) -> WorkingSurface:
    """The working surface of a rest surface and its targets (see the module docstring)."""
    rest = np.asarray(rest, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    targets = tuple(np.asarray(t, dtype=np.float64) for t in targets)
    area = float(triangle_areas(rest, faces).sum())
    # Edge of the equilateral triangulation with the given vertex count (V ~ 2 A / (sqrt(3) l^2)).
    def edge_for(count: int) -> float:
        return math.sqrt(2.0 * area / (math.sqrt(3.0) * count))

    bad_share = float(np.mean(triangle_aspect_ratios(rest, faces) > params.max_aspect_ratio))
    if params.edge_length > 0:
        edge, reason = params.edge_length, "surface.edge_length is set"
    elif len(rest) > params.max_vertices:
        edge, reason = edge_for(params.max_vertices), f"more than surface.max_vertices = {params.max_vertices}"
    elif bad_share > params.max_bad_share:
        edge = edge_for(len(rest))
        reason = (f"{100 * bad_share:.1f} % of the triangles have an aspect ratio above "
                  f"surface.max_aspect_ratio = {params.max_aspect_ratio:g}")
    else:
        return WorkingSurface(rest, faces, targets, False, math.nan, 0.0, "")
    # Shorter edges bring the working surface closer to the input, within the vertex budget:
    # max_vertices, and for a surface remeshed only for its slivers 1.5 times its own count
    # (the figure-in-metres of the corpus went from 4,988 to 9,901 vertices without the cap).
    budget = params.max_vertices if len(rest) > params.max_vertices else min(params.max_vertices,
                                                                             int(1.5 * len(rest)))
    finest = min(edge, edge_for(budget)) if params.edge_length <= 0 else edge
    for refinement in range(params.max_refinements + 1):
        vertices, working_faces = _remesh(rest, faces, edge, params)
        # Both ways: the working vertices to the input, and the input's vertices to the working
        # surface. The first query's triangles and weights are also the targets' mapping.
        there, triangle, weights = _closest(vertices, rest, faces)
        back, _, _ = _closest(rest, vertices, working_faces)
        deviation = float(max(there.max(initial=0.0), back.max(initial=0.0)))
        if (deviation <= params.max_deviation or refinement == params.max_refinements
                or edge * params.refine_factor < finest):
            break
        edge *= params.refine_factor
    mapped = tuple(np.einsum("kc,kcd->kd", weights, target[faces[triangle]]) for target in targets)
    # The working rest surface is the same map applied to the rest (on the surface up to round-off).
    rest_mapped = np.einsum("kc,kcd->kd", weights, rest[faces[triangle]])
    return WorkingSurface(rest_mapped, working_faces, mapped, True, edge, deviation, reason,
                          deviation <= params.max_deviation)
