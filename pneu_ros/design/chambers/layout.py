"""Geometry setup I (paper Sec. 4.1-4.2): target deformations, rigid regions, chambers.

From a rest surface and K target surfaces of the same connectivity:

1. validate the inputs and find the anchored vertices (moved by no target);
2. refuse targets whose boundary strain directions disagree across targets on more than
   20 % of the surface (they would break the frame of Sec. 4.3);
3. tetrahedralize the rest shape and deform it to each target by the boundary-driven
   Neo-Hookean solve of the FEM core, with the softest material;
4. detect always-rigid tets (greedy clustering of F on tets and on boundary facets);
5. cluster the other tets by their volume-change descriptors, merge small clusters, keep
   the clusters that gain volume as chambers (refuse when none does);
6. build one smooth watertight chamber surface per cluster with walls of at least 6 mm;
7. sample the principal Green strain directions on every chamber triangle for the frame.

Units: m and m^3 inside; files in mm.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ...errors import InputError, RefusedError
from ...mesh.labels import ChamberLabel
from ...mesh.tetmesh import TET_FACES, TetMesh
from ...mesh.validate import triangle_areas
from .strain import chamber_strain_field, violated_facets

if TYPE_CHECKING:
    from .surfaces import SurfaceParams

Surface = tuple[NDArray[np.float64], NDArray[np.int64]]

LABEL_ALWAYS_RIGID = ChamberLabel.ALWAYS_RIGID
LABEL_SOFT = ChamberLabel.SOFT


@dataclasses.dataclass(frozen=True)
class ChamberParams:
    """Parameters of the chamber construction; defaults are the paper's values.

    Attributes:
        gradient_threshold: region growing merges when ``||F_l - F_m||_F^2 <=`` this (0.03).
        rigid_threshold: r_thres, rigid when ``max(|1/s_min - 1|, |s_max - 1|) <=`` this (0.01).
        merge_ratio: clusters with V_r below this merge into their largest neighbour (0.02).
        min_volume_gain: a cluster gains volume when its relative volume change exceeds this
            for some target. The paper says "increased" (0); a small positive tolerance keeps
            discretization noise of volume-preserving targets (the pure twist) from counting.
        descriptor_margin: a descriptor entry is 1 only when the tet's relative volume gain
            at that target exceeds this and beats every other target's by this (not in the
            paper, which takes the plain maximum; see
            :func:`~pneu_ros.design.chambers.clusters.volume_descriptors`).
        max_strain_angle_deg: facets whose principal strain directions differ by more are
            violated (20).
        max_violated_share: refuse above this share of violated surface area (0.2).
        strain_anisotropy_tolerance: a facet with ``lambda_1 - lambda_2`` below this has no
            principal direction in that target (not in the paper).
        anchor_tolerance: a vertex no target moves by more than this times the bounding box
            diagonal is anchored (1e-6).
        wall_thickness: minimum distance of every chamber vertex to the outer surface and to
            other chambers, m (6 mm).
        softest_youngs_modulus: E of the softest material, Pa (the boundary-driven shapes do
            not depend on it).
        poisson_ratio: nu of the soft material.
        element: the tet element of the boundary-driven deformation: ``"linear"``, not the FEM
            core's default. The deformation is a geometric map that says where a target gains
            volume; with the nodal-pressure element, whose tets may change volume against their
            neighbours, its Newton solve does not converge on volume-gaining targets (measured:
            cylinder-expand, bending-cylinder and breathing at --coarse, residual 0.2-0.6 after
            50 steps), while the linear tet solves all eight scenes.
        fem_tolerance: relative force residual of the boundary-driven Newton solve (volume
            changes need far less than the FEM core's default accuracy).
        max_tet_volume: TetGen volume bound, m^3 (0: none, or the bound below).
        max_tet_edge: with two or more targets and no ``max_tet_volume``, the tets are bounded
            to the volume of a regular tet of this edge, m (not in the paper; 0, the default:
            off). The descriptor compares a tet's volume gains between targets; a tet as wide as
            the wall averages a bend's strain profile across the cross-section, its gains come
            out nearly equal, and mirror-symmetric targets get chambers of unequal size (the
            bending cylinder's four: 2.02 / 1.54 / 1.11 / 0.44 cm^3 on the quality mesh,
            2.00-2.17 at 4.5 mm). It is off because the finer mesh also moves the always-rigid
            region, which depends on where the region growing's seeds fall: the user corpus's
            figure with two poses then lost most of one chamber (0.97 -> 0.06 cm^3) and missed
            (2.39e-2 against 7.81e-3). One target compares nothing and keeps the quality mesh.
        max_tets: the bound above is relaxed so that the object holds about this many tets at
            most (a large object at a 4.5 mm edge would need millions).
        grid_spacing, smoothing_sigma, thickness_margin, target_edge_length: chamber surface
            reconstruction, m (see :mod:`pneu_ros.design.chambers.surfaces`).
        max_decimation: largest share of the contour's triangles removed by decimation.
        relaxation_iterations, taubin_iterations: tangential relaxation and Taubin smoothing.
        max_refinement_iterations: Laplacian thickness refinement rounds.
        merge_same_target: unite touching chambers that inflate most towards the same target
            (not in the paper; see :func:`_merge_touching_chambers`).
        rigid_patch_area: m²; a connected patch of boundary facets that are each rigid in
            every target is always-rigid once it is this large (not in the paper; see
            :func:`pneu_ros.design.chambers.rigid.rigid_patches`). 0: the paper's clusters only.
        soft_reach: m; soft tets (no decisive target) of a chamber's Voronoi cell within this
            distance of its region give the chamber room before the wall cuts (not in the paper;
            off by default: docs/chambers.md). 0: the chamber's own tets only.
        seed: random seed of the region growing.
    """

    gradient_threshold: float = 0.03
    rigid_threshold: float = 0.01
    merge_ratio: float = 0.02
    min_volume_gain: float = 0.01
    descriptor_margin: float = 0.02
    max_strain_angle_deg: float = 20.0
    max_violated_share: float = 0.2
    strain_anisotropy_tolerance: float = 1e-3
    anchor_tolerance: float = 1e-6
    wall_thickness: float = 6e-3
    softest_youngs_modulus: float = 1.0e6
    poisson_ratio: float = 0.45
    element: str = "linear"
    fem_tolerance: float = 1e-6
    max_tet_volume: float = 0.0
    max_tet_edge: float = 0.0
    max_tets: int = 60000
    grid_spacing: float = 0.8e-3
    smoothing_sigma: float = 1.0e-3
    thickness_margin: float = 0.6e-3
    target_edge_length: float = 1.5e-3
    max_decimation: float = 0.6
    relaxation_iterations: int = 3
    taubin_iterations: int = 10
    max_refinement_iterations: int = 30
    merge_same_target: bool = True
    rigid_patch_area: float = 1.44e-4
    soft_reach: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        from ...config import check_ranges

        check_ranges(self, "chambers",
                     positive=("wall_thickness", "softest_youngs_modulus", "fem_tolerance", "grid_spacing",
                               "smoothing_sigma", "target_edge_length", "max_strain_angle_deg"),
                     non_negative=("gradient_threshold", "rigid_threshold", "merge_ratio", "min_volume_gain",
                                   "descriptor_margin", "max_violated_share", "strain_anisotropy_tolerance",
                                   "anchor_tolerance", "max_tet_volume", "max_tet_edge", "max_tets",
                                   "thickness_margin", "max_decimation",
                                   "relaxation_iterations", "taubin_iterations", "max_refinement_iterations",
                                   "rigid_patch_area", "soft_reach"))
        if not -1.0 < self.poisson_ratio < 0.5:
            raise InputError(f"chambers.poisson_ratio: must lie in (-1, 0.5), got {self.poisson_ratio}")


@dataclasses.dataclass(frozen=True, eq=False)
class ChamberLayout:
    """The result of the chamber construction.

    Attributes:
        rest_vertices: ``(n, 3) float64`` m, the input rest surface.
        faces: ``(f, 3) int64``.
        targets: K ``(n, 3)`` m.
        target_names: K names.
        fixed: ``(n,) bool`` anchored surface vertices.
        tet_mesh: the rest tet mesh; its first n vertices are ``rest_vertices``.
        deformed: K ``(n_tet_vertices, 3)`` m, the tet mesh deformed to each target.
        tet_label: ``(m,) int64``: -2 always-rigid, -1 soft, i >= 0 chamber i.
        chamber_surfaces: per chamber ``(V (k, 3) m, F (g, 3))``, watertight, outward.
        chamber_inflating_target: per chamber, the target in which it gains most volume.
        chamber_rest_volumes: per chamber, the rest volume of its tet cluster, m^3.
        chamber_volume_changes: per chamber ``(K,)`` relative volume change of its cluster.
        chamber_strain_directions: per chamber ``(g, 2, 3)`` unit principal Green strain
            directions (major, minor) per surface triangle, from the chamber's strain target.
        chamber_strain_eigenvalues: per chamber ``(g, 2)`` principal Green strains (major first).
        chamber_strain_targets: per chamber, the target those strains are from: the one with
            the largest area-weighted principal strain (the frame follows it).
        min_wall_thickness: the smallest vertex clearance measured, m.
        violated_share: share of the surface area with violated facets.
        dropped_regions: (rest volume m^3, inflating target) of each inflating region too
            thin to hold a chamber inside its walls; its tets are soft.
    """

    rest_vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    targets: tuple[NDArray[np.float64], ...]
    target_names: tuple[str, ...]
    fixed: NDArray[np.bool_]
    tet_mesh: TetMesh
    deformed: tuple[NDArray[np.float64], ...]
    tet_label: NDArray[np.int64]
    chamber_surfaces: tuple[Surface, ...]
    chamber_inflating_target: tuple[int, ...]
    chamber_rest_volumes: tuple[float, ...]
    chamber_volume_changes: tuple[NDArray[np.float64], ...]
    chamber_strain_directions: tuple[NDArray[np.float64], ...]
    chamber_strain_eigenvalues: tuple[NDArray[np.float64], ...]
    chamber_strain_targets: tuple[int, ...]
    min_wall_thickness: float
    violated_share: float
    dropped_regions: tuple[tuple[float, int], ...] = ()

    @property
    def n_chambers(self) -> int:
        return len(self.chamber_surfaces)

    @property
    def n_always_rigid(self) -> int:
        return int(np.sum(self.tet_label == LABEL_ALWAYS_RIGID))

    def summary(self) -> dict[str, Any]:
        """The content of ``chambers.json``."""
        return {
            "n_chambers": self.n_chambers,
            "target_names": list(self.target_names),
            "chambers": [
                {"index": i, "rest_volume_m3": float(self.chamber_rest_volumes[i]),
                 "inflating_target": int(self.chamber_inflating_target[i]),
                 "inflating_target_name": self.target_names[self.chamber_inflating_target[i]],
                 "relative_volume_change": [float(v) for v in self.chamber_volume_changes[i]],
                 "surface_vertices": int(len(self.chamber_surfaces[i][0])),
                 "surface_volume_m3": float(_surface_volume(*self.chamber_surfaces[i]))}
                for i in range(self.n_chambers)],
            "min_wall_thickness_m": float(self.min_wall_thickness),
            "always_rigid_tets": self.n_always_rigid,
            "soft_tets": int(np.sum(self.tet_label == LABEL_SOFT)),
            "n_tets": int(self.tet_mesh.n_tets),
            "n_tet_vertices": int(self.tet_mesh.n_vertices),
            "n_boundary_vertices": int(len(self.rest_vertices)),
            "anchored_vertices": int(np.sum(self.fixed)),
            "violated_area_share": float(self.violated_share),
            "dropped_regions_too_thin": [{"rest_volume_m3": v, "inflating_target": k}
                                         for v, k in self.dropped_regions],
        }

    def save(self, directory: str | os.PathLike[str], picture: bool = True) -> None:
        """Write the bundle into ``directory`` (which the caller makes atomic).

        Files: ``chambers.json``, ``chamber_<i>.obj`` (mm), ``deformed_<target>.vtu`` (mm,
        with cell data F, volume_change (m^3), relative_volume_change and label),
        ``layout.npz`` (everything, SI, for :meth:`load`) and ``chambers.png``.
        """
        from ...atomic import atomic_path, write_text_atomic
        from ...mesh import write_surface, write_tet_mesh
        from ...mesh.tetmesh import tet_deformation_gradients

        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        for i, (v, f) in enumerate(self.chamber_surfaces):
            write_surface(out / f"chamber_{i}.obj", v, f, units="mm")
        rest_volumes = self.tet_mesh.volumes
        for name, x in zip(self.target_names, self.deformed, strict=True):
            gradients = tet_deformation_gradients(self.tet_mesh.vertices, x, self.tet_mesh.tets)
            change = _tet_volumes(x, self.tet_mesh.tets) - rest_volumes
            write_tet_mesh(out / f"deformed_{_safe(name)}.vtu", self.tet_mesh.with_vertices(x),
                           cell_data={"F": gradients.reshape(-1, 9), "volume_change": change,
                                      "relative_volume_change": change / rest_volumes,
                                      "label": self.tet_label}, units="mm")
        arrays: dict[str, NDArray] = {
            "rest_vertices": self.rest_vertices, "faces": self.faces, "fixed": self.fixed,
            "tet_vertices": self.tet_mesh.vertices, "tets": self.tet_mesh.tets, "region": self.tet_mesh.region,
            "tet_label": self.tet_label,
            "chamber_inflating_target": np.asarray(self.chamber_inflating_target, dtype=np.int64),
            "chamber_rest_volumes": np.asarray(self.chamber_rest_volumes, dtype=np.float64),
            "chamber_strain_targets": np.asarray(self.chamber_strain_targets, dtype=np.int64),
            "min_wall_thickness": np.asarray(self.min_wall_thickness),
            "violated_share": np.asarray(self.violated_share),
        }
        for k, (t, d) in enumerate(zip(self.targets, self.deformed, strict=True)):
            arrays[f"target_{k}"] = t
            arrays[f"deformed_{k}"] = d
        for i in range(self.n_chambers):
            arrays[f"chamber_{i}_vertices"], arrays[f"chamber_{i}_faces"] = self.chamber_surfaces[i]
            arrays[f"chamber_{i}_volume_changes"] = self.chamber_volume_changes[i]
            arrays[f"chamber_{i}_strain_directions"] = self.chamber_strain_directions[i]
            arrays[f"chamber_{i}_strain_eigenvalues"] = self.chamber_strain_eigenvalues[i]
        with atomic_path(out / "layout.npz") as tmp:
            with open(tmp, "wb") as handle:
                # mypy checks the ** values against allow_pickle: bool too (no key here is allow_pickle).
                np.savez_compressed(handle, **arrays)  # type: ignore[arg-type]
        summary = self.summary()
        write_text_atomic(out / "chambers.json", json.dumps(summary, indent=2) + "\n")
        if picture:
            from .plot import plot_layout

            plot_layout(self, out / "chambers.png")

    @classmethod
    def load(cls, directory: str | os.PathLike[str]) -> ChamberLayout:
        """Read a bundle written by :meth:`save`."""
        path = Path(directory) / "layout.npz"
        if not path.is_file():
            raise InputError(f"{path}: no such file (not a chamber layout directory)")
        summary = json.loads((Path(directory) / "chambers.json").read_text())
        with np.load(path) as data:
            k = len(summary["target_names"])
            n = int(summary["n_chambers"])
            if "chamber_strain_targets" not in data:
                raise InputError(f"{path}: written by an older pneu_ros without the chambers' strain targets; "
                                 "run `pneu chambers` (or `pneu design`) again")
            return cls(
                rest_vertices=data["rest_vertices"], faces=data["faces"],
                targets=tuple(data[f"target_{j}"] for j in range(k)),
                target_names=tuple(summary["target_names"]), fixed=data["fixed"],
                tet_mesh=TetMesh(data["tet_vertices"], data["tets"], data["region"]),
                deformed=tuple(data[f"deformed_{j}"] for j in range(k)), tet_label=data["tet_label"],
                chamber_surfaces=tuple((data[f"chamber_{i}_vertices"], data[f"chamber_{i}_faces"]) for i in range(n)),
                chamber_inflating_target=tuple(int(v) for v in data["chamber_inflating_target"]),
                chamber_rest_volumes=tuple(float(v) for v in data["chamber_rest_volumes"]),
                chamber_volume_changes=tuple(data[f"chamber_{i}_volume_changes"] for i in range(n)),
                chamber_strain_directions=tuple(data[f"chamber_{i}_strain_directions"] for i in range(n)),
                chamber_strain_eigenvalues=tuple(data[f"chamber_{i}_strain_eigenvalues"] for i in range(n)),
                chamber_strain_targets=tuple(int(t) for t in data["chamber_strain_targets"]),
                min_wall_thickness=float(data["min_wall_thickness"]),
                violated_share=float(data["violated_share"]),
                dropped_regions=tuple((float(d["rest_volume_m3"]), int(d["inflating_target"]))
                                      for d in summary.get("dropped_regions_too_thin", [])),
            )


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _tet_volumes(x: NDArray[np.float64], tets: NDArray[np.int64]) -> NDArray[np.float64]:
    from ...mesh.tetmesh import signed_tet_volumes

    return signed_tet_volumes(x, tets)


def _surface_volume(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> float:
    from ...mesh.validate import signed_volume

    return signed_volume(vertices, faces)


# --------------------------------------------------------------------------------------------
# Input checks


def validate_inputs(rest_vertices: NDArray[np.float64], faces: NDArray[np.int64],
                    targets: tuple[NDArray[np.float64], ...] | list[NDArray[np.float64]],
                    rest_name: str = "rest", target_names: tuple[str, ...] | list[str] | None = None,
                    target_faces: list[NDArray[np.int64]] | None = None) -> None:
    """Check the rest and target surfaces (paper Sec. 4: same connectivity).

    Raises:
        InputError: no target; a target with another vertex count or other faces (naming the
            target and the first mismatch); a surface that is not watertight, consistently
            oriented, free of degenerate faces, or finite, or that intersects itself (naming
            where).
    """
    from ...mesh.validate import check_no_self_intersection, validate_surface

    names = list(target_names) if target_names is not None else [f"target {k}" for k in range(len(targets))]
    if len(targets) < 1:
        raise InputError("targets: need at least one target surface (K >= 1), got none")
    rest = np.asarray(rest_vertices)
    faces = np.asarray(faces)
    validate_surface(rest, faces, rest_name)
    _check_one_shell(rest, faces, rest_name)
    for k, (target, name) in enumerate(zip(targets, names, strict=True)):
        target = np.asarray(target)
        if target.shape != rest.shape:
            raise InputError(f"{name}: has {len(target)} vertices, but {rest_name} has {len(rest)}")
        if target_faces is not None:
            other = np.asarray(target_faces[k])
            if other.shape != faces.shape:
                raise InputError(f"{name}: has {len(other)} faces, but {rest_name} has {len(faces)}")
            mismatch = np.flatnonzero(np.any(other != faces, axis=1))
            if len(mismatch):
                i = int(mismatch[0])
                raise InputError(f"{name}: face {i} is {other[i].tolist()} but {rest_name} has {faces[i].tolist()} "
                                 f"(targets must share the rest mesh's connectivity)")
        validate_surface(target, faces, name)
    # A surface that crosses itself has no inside; a target that does cannot be reached.
    check_no_self_intersection(rest, faces, rest_name)
    for target, name in zip(targets, names, strict=True):
        check_no_self_intersection(np.asarray(target), faces, name)


def _check_one_shell(vertices: NDArray[np.float64], faces: NDArray[np.int64], name: str) -> None:
    """Refuse a surface made of several closed shells (separate bodies, or a hollow one)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(vertices)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    count, label = connected_components(graph, directed=False)
    if count > 1:
        sizes = np.bincount(label)
        second = int(np.argsort(sizes)[-2])
        x, y, z = (1e3 * vertices[label == second].mean(axis=0)).tolist()
        raise InputError(f"{name}: the surface has {count} separate shells (the second largest, {sizes[second]} "
                         f"vertices, around ({x:.1f}, {y:.1f}, {z:.1f}) mm); design each body on its own")


def anchored_vertices(rest_vertices: NDArray[np.float64], targets: tuple[NDArray[np.float64], ...],
                      tolerance: float, selector: NDArray[np.bool_] | None = None) -> NDArray[np.bool_]:
    """Vertices ``(n,) bool`` that no target moves by more than ``tolerance`` times the bounding
    box diagonal, or-ed with an optional ``selector (n,) bool``."""
    diagonal = float(np.linalg.norm(np.ptp(rest_vertices, axis=0)))
    motion = np.max(np.stack([np.linalg.norm(t - rest_vertices, axis=1) for t in targets]), axis=0)
    fixed = motion <= tolerance * diagonal
    if selector is not None:
        selector = np.asarray(selector, dtype=bool)
        if selector.shape != fixed.shape:
            raise InputError(f"fixed: expected a mask of {len(fixed)} vertices, got shape {selector.shape}")
        fixed = fixed | selector
    return fixed


# --------------------------------------------------------------------------------------------
# Pipeline pieces (pure, testable without the FEM)


def boundary_facet_owners(tets: NDArray[np.int64], faces: NDArray[np.int64], n_vertices: int) -> NDArray[np.int64]:
    """The tet ``(f,) int64`` owning each boundary triangle ``faces (f, 3)``."""
    def key(tri: NDArray[np.int64]) -> NDArray[np.int64]:
        s = np.sort(tri, axis=1).astype(np.int64)
        return (s[:, 0] * n_vertices + s[:, 1]) * n_vertices + s[:, 2]

    tet_faces = tets[:, TET_FACES].reshape(-1, 3)  # matched by sorted keys: orientation does not matter
    tet_keys = key(tet_faces)
    order = np.argsort(tet_keys)
    face_keys = key(faces)
    position = np.searchsorted(tet_keys[order], face_keys)
    position = np.minimum(position, len(order) - 1)
    found = tet_keys[order][position] == face_keys
    if not found.all():
        raise RefusedError(f"tet mesh: {int(np.sum(~found))} surface triangles are not tet faces "
                           f"(the tet mesh did not keep the input surface)")
    return order[position] // 4


def always_rigid_tets(rest: NDArray[np.float64], deformed: tuple[NDArray[np.float64], ...], tets: NDArray[np.int64],
                      surface_rest: NDArray[np.float64], surface_targets: tuple[NDArray[np.float64], ...],
                      faces: NDArray[np.int64], params: ChamberParams) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Always-rigid tets ``(m,)`` and always-rigid boundary facets ``(f,)`` (paper Sec. 4.2)."""
    from ...mesh.tetmesh import tet_deformation_gradients
    from ...mesh.surface_strain import triangle_deformation_gradients
    from .rigid import (adjacency_matrix, greedy_clusters, rigid_cluster_mask, rigid_patches, tet_adjacency,
                        triangle_adjacency)

    tet_graph = adjacency_matrix(tet_adjacency(tets), len(tets))
    face_graph = adjacency_matrix(triangle_adjacency(faces), len(faces))
    tet_rigid = np.ones(len(tets), dtype=bool)
    face_rigid = np.ones(len(faces), dtype=bool)
    for k, (x, target) in enumerate(zip(deformed, surface_targets, strict=True)):
        gradients = tet_deformation_gradients(rest, x, tets)
        labels = greedy_clusters(gradients, tet_graph, params.gradient_threshold, params.seed + k)
        tet_rigid &= rigid_cluster_mask(gradients, labels, params.rigid_threshold)
        face_gradients = triangle_deformation_gradients(surface_rest, target, faces)
        face_labels = greedy_clusters(face_gradients, face_graph, params.gradient_threshold, params.seed + k)
        rigid = rigid_cluster_mask(face_gradients, face_labels, params.rigid_threshold)
        if params.rigid_patch_area > 0:
            rigid |= rigid_patches(face_gradients, face_graph, surface_rest, faces, params.rigid_threshold,
                                   params.rigid_patch_area)
        face_rigid &= rigid
    owners = boundary_facet_owners(tets, faces, len(rest))
    tet_rigid[owners[face_rigid]] = True
    return tet_rigid, face_rigid


def chamber_clusters(rest_volumes: NDArray[np.float64], volume_changes: NDArray[np.float64],
                     pairs: NDArray[np.int64], always_rigid: NDArray[np.bool_], params: ChamberParams
                     ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Cluster the non-rigid tets into chamber candidates and keep those that gain volume.

    Args:
        rest_volumes: ``(m,)`` m^3.
        volume_changes: ``(m, K)`` m^3, deformed minus rest volume per target.
        pairs: ``(p, 2)`` face-adjacent tets.
        always_rigid: ``(m,)``.

    Returns:
        labels ``(m,)`` (-2 always-rigid, -1 soft, i chamber), chamber rest volumes ``(c,)``
        m^3 and relative volume changes ``(c, K)``, chambers ordered by descending volume.

    Raises:
        RefusedError: no cluster gains volume for any target.
    """
    from .clusters import (cluster_volume_changes, descriptor_components, merge_small_clusters,
                                    volume_descriptors)

    active = ~always_rigid
    if not active.any():
        raise RefusedError("every tet is rigid in every target: nothing can be inflated")
    descriptor = volume_descriptors(volume_changes, rest_volumes, params.descriptor_margin)
    components = descriptor_components(descriptor, pairs, active)
    labels, roots = merge_small_clusters(components, rest_volumes, pairs, params.merge_ratio)
    volume, change = cluster_volume_changes(labels, rest_volumes, volume_changes)
    relative = change / volume[:, None]
    # Each merged cluster keeps the descriptor of the component it grew from; only a
    # cluster with a 1 entry "should be inflated" (paper Sec. 4.2).
    first_tet = np.zeros(int(components.max()) + 1, dtype=np.int64)
    first_tet[components[active]] = np.flatnonzero(active)
    inflatable = np.any(descriptor[first_tet[roots]] == 1, axis=1)
    # A cluster still below V_r after merging had no neighbour to merge into (it is walled in
    # by rigid tets): too small to get an air tube, it stays soft material.
    large = volume / volume.sum() >= params.merge_ratio
    gains = (np.max(relative, axis=1) > params.min_volume_gain) & large & inflatable
    if not gains.any():
        best = float(np.max(relative[large] if large.any() else relative))
        if best <= params.min_volume_gain:
            raise RefusedError(
                f"no region gains volume in any target (largest relative gain of a region {best * 100:.2f} % "
                f"<= {params.min_volume_gain * 100:g} %): pneumatic chambers can only inflate, so add an "
                f"expansion to the targets (a pure twist cannot be realized)")
        raise RefusedError(
            f"no region gains volume distinctly in one target (regions gain up to {best * 100:.2f} %, but "
            f"about equally in every target, by less than {params.descriptor_margin * 100:g} % apart): chambers "
            f"cannot be told apart; make each target inflate its own region")
    if params.merge_same_target:
        labels, volume, change, gains = _merge_touching_chambers(labels, volume, change, gains, pairs)
        relative = change / volume[:, None]
    chambers = np.flatnonzero(gains)
    chambers = chambers[np.argsort(-volume[chambers], kind="stable")]
    remap = np.full(len(volume), LABEL_SOFT, dtype=np.int64)
    remap[chambers] = np.arange(len(chambers))
    out = np.full(len(labels), LABEL_SOFT, dtype=np.int64)
    out[labels >= 0] = remap[labels[labels >= 0]]
    out[always_rigid] = LABEL_ALWAYS_RIGID
    return out, volume[chambers], relative[chambers]


def _merge_touching_chambers(labels: NDArray[np.int64], volume: NDArray[np.float64], change: NDArray[np.float64],
                             gains: NDArray[np.bool_], pairs: NDArray[np.int64]
                             ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Unite face-adjacent gaining clusters that inflate most towards the same target.

    Not in the paper. Its V_r merge leaves a candidate alone once it holds 2 % of the
    non-rigid volume, and where that volume is small (a mostly rigid object such as the
    breathing frog) a few large interior tets next to the real chamber pass it and become
    chambers of their own. Two touching chambers driven by the same target would get the
    same pressure schedule anyway: separate control (paper Sec. 4.2, principle 2) is only
    needed between different targets, so they are one chamber.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(volume)
    inflating = np.argmax(change / volume[:, None], axis=1)
    a, b = labels[pairs[:, 0]], labels[pairs[:, 1]]
    joined = (a >= 0) & (b >= 0) & (a != b)
    a, b = a[joined], b[joined]
    same = gains[a] & gains[b] & (inflating[a] == inflating[b])
    if not same.any():
        return labels, volume, change, gains
    graph = coo_matrix((np.ones(int(same.sum())), (a[same], b[same])), shape=(n, n))
    _, root = connected_components(graph, directed=False)
    _, compact = np.unique(root, return_inverse=True)
    compact = compact.ravel()
    merged = int(compact.max()) + 1
    out = np.where(labels >= 0, compact[np.maximum(labels, 0)], labels)
    new_volume = np.bincount(compact, weights=volume, minlength=merged)
    new_change = np.stack([np.bincount(compact, weights=change[:, k], minlength=merged)
                           for k in range(change.shape[1])], axis=1)
    new_gains = np.bincount(compact, weights=gains.astype(np.float64), minlength=merged) > 0
    # numpy's stub types bincount as intp, even with float weights.
    return out, new_volume, new_change, new_gains  # type: ignore[return-value]


def check_strain_directions(rest: NDArray[np.float64], targets: tuple[NDArray[np.float64], ...],
                            faces: NDArray[np.int64], params: ChamberParams) -> float:
    """Share of the surface area with violated facets; refuse above ``max_violated_share``."""

    if len(targets) < 2:
        return 0.0
    violated = violated_facets(rest, targets, faces, params.max_strain_angle_deg, params.strain_anisotropy_tolerance)
    area = triangle_areas(rest, faces)
    share = float(area[violated].sum() / area.sum())
    if share > params.max_violated_share:
        raise RefusedError(
            f"{share * 100:.1f} % of the surface area has principal strain directions differing by more than "
            f"{params.max_strain_angle_deg:g} degrees across targets (limit {params.max_violated_share * 100:g} %); "
            f"redesign the targets so that they stretch the surface in similar directions")
    return share


def surface_params(params: ChamberParams) -> SurfaceParams:
    from .surfaces import SurfaceParams

    return SurfaceParams(wall_thickness=params.wall_thickness, grid_spacing=params.grid_spacing,
                         smoothing_sigma=params.smoothing_sigma, thickness_margin=params.thickness_margin,
                         target_edge_length=params.target_edge_length, max_decimation=params.max_decimation,
                         relaxation_iterations=params.relaxation_iterations,
                         taubin_iterations=params.taubin_iterations,
                         max_refinement_iterations=params.max_refinement_iterations,
                         soft_reach=params.soft_reach)


def build_chamber_surfaces(tet_mesh: TetMesh, tet_label: NDArray[np.int64], outer: Surface,
                           params: ChamberParams) -> tuple[list[Surface], list[int], float]:
    """Smooth chamber surfaces with walls of ``params.wall_thickness``.

    Returns:
        the surfaces, the chamber ids they belong to (a region too thin to keep anything
        inside its walls gets no surface and is left out) and the minimum clearance (m).

    Raises:
        RefusedError: no region can hold a chamber, walls that the refinement could not
            clear, or surfaces TetGen cannot mesh as holes.
    """
    from ...mesh.validate import _concatenate, check_no_self_intersection, validate_surface
    from .surfaces import contour_chambers, rasterize_labels, refine_thickness

    sp = surface_params(params)
    n_chambers = int(tet_label.max()) + 1
    pad = params.wall_thickness + 4 * params.grid_spacing + 3 * params.smoothing_sigma
    origin, labels, inside = rasterize_labels(tet_mesh.vertices, tet_mesh.tets, tet_label, outer,
                                              params.grid_spacing, pad)
    contoured = contour_chambers(origin, labels, inside, n_chambers, sp)
    kept = [i for i, surface in enumerate(contoured) if surface is not None]
    if not kept:
        raise RefusedError(f"no inflating region is thick enough for a chamber with "
                           f"{params.wall_thickness * 1e3:g} mm walls; make the inflating regions larger")
    surfaces = [surface for surface in contoured if surface is not None]  # those of kept, in order
    surfaces, clearance, _ = refine_thickness(surfaces, outer, sp)
    if clearance < params.wall_thickness * (1 - 1e-6):
        raise RefusedError(f"chambers: walls of {params.wall_thickness * 1e3:g} mm could not be reached "
                           f"(thinnest {clearance * 1e3:.2f} mm after refinement)")
    # Usable as TetGen holes: each chamber closed and oriented, and the union of the outer
    # surface and all chambers free of intersections (TetGen's exact check). Inside/outside
    # is already implied by the clearances measured with winding numbers.
    try:
        for i, (v, f) in enumerate(surfaces):
            validate_surface(v, f, f"chamber {i}")
        check_no_self_intersection(*_concatenate([outer, *surfaces]), "the outer surface with the chambers")
    except InputError as exc:
        raise RefusedError(f"chamber surfaces are not usable as TetGen holes: {exc}") from None
    return surfaces, kept, clearance


# --------------------------------------------------------------------------------------------


def split_unflipped_boundary_tets(mesh: TetMesh, n_boundary: int, targets: tuple[NDArray[np.float64], ...]
                                  ) -> TetMesh:
    """The paper's split of tets whose four vertices lie on the surface, for those that no target
    flips. A flipped one stays whole: no centroid could untangle it (the children's signed
    volumes add up to the parent's), and the boundary-driven solve leaves it out, exactly, since
    its energy is constant (see :class:`~pneu_ros.fem.BoundaryDrivenSolver`)."""
    from ...mesh.tetmesh import signed_tet_volumes
    from ...mesh.tetrahedralize import split_tets_at_centroids

    surface_only = np.all(mesh.tets < n_boundary, axis=1)
    flipped = np.zeros(mesh.n_tets, dtype=bool)
    for target in targets:
        placed = mesh.vertices.copy()
        placed[:n_boundary] = target
        flipped |= surface_only & (signed_tet_volumes(placed, mesh.tets) <= 0)
    vertices, tets, region = split_tets_at_centroids(mesh.vertices, mesh.tets, mesh.region, surface_only & ~flipped)
    return TetMesh(vertices, tets, region)


def deform_to_targets(tet_mesh: TetMesh, targets: tuple[NDArray[np.float64], ...], params: ChamberParams,
                      quiet: bool = True, target_names: tuple[str, ...] | None = None
                      ) -> tuple[NDArray[np.float64], ...]:
    """Boundary-driven Neo-Hookean deformation of the tet mesh to each target (paper Sec. 4.1).

    The outer-surface vertices (the first n of the tet mesh) are placed at the target and the
    interior minimizes the elastic energy of the softest material.
    """
    from ...errors import ConvergenceError
    from ...fem import BoundaryDrivenSolver, ElasticModel, FemParams

    fem_params = FemParams(newton_tolerance=params.fem_tolerance, poisson_ratio=params.poisson_ratio,
                           element=params.element)
    model = ElasticModel(tet_mesh, params.softest_youngs_modulus, params.poisson_ratio, element=params.element)
    # One solver for all targets: Laplacian factorization, pattern and analysis made once.
    solver = BoundaryDrivenSolver(model, np.arange(len(targets[0])))
    import sys

    from tqdm import tqdm

    out = []
    progress = tqdm(list(enumerate(targets)), desc="deforming to targets", unit="target", file=sys.stderr,
                    disable=quiet or not sys.stderr.isatty())
    for k, target in progress:
        try:
            result = solver.solve(target, params=fem_params)
        except ConvergenceError as exc:
            raise ConvergenceError(f"target {target_names[k] if target_names else k}: {exc}") from None
        if not result.converged:
            raise ConvergenceError(f"target {target_names[k] if target_names else k}: the boundary-driven "
                                   f"deformation did not converge "
                                   f"(residual {result.residual:.3g} after {result.newton_iterations} Newton steps)")
        out.append(np.asarray(result.x, dtype=np.float64).reshape(-1, 3))
    return tuple(out)


def analysis_tet_volume(rest_vertices: NDArray[np.float64], faces: NDArray[np.int64], n_targets: int,
                        params: ChamberParams) -> float | None:
    """TetGen's volume bound (m^3) for the chamber analysis's tet mesh, or None (quality only):
    ``params.max_tet_volume`` if set; with two or more targets, the volume of a regular tet of
    edge ``params.max_tet_edge``, relaxed to at most about ``params.max_tets`` tets."""
    from ...fem.pneumatic import chamber_volume

    if params.max_tet_volume > 0:
        return params.max_tet_volume
    if n_targets < 2 or params.max_tet_edge <= 0:
        return None
    regular = params.max_tet_edge ** 3 / (6.0 * math.sqrt(2.0))
    # TetGen's tets average about half the bound (the bending cylinder at 1e-8 m^3: 18,657 tets
    # in 1.0e-4 m^3), smaller still near a fine surface.
    floor = 2.0 * chamber_volume(rest_vertices, faces) / max(params.max_tets, 1)
    return max(regular, floor)


def build_chamber_layout(rest_vertices: NDArray[np.float64], faces: NDArray[np.int64],
                         targets: tuple[NDArray[np.float64], ...] | list[NDArray[np.float64]],
                         params: ChamberParams = ChamberParams(), fixed: NDArray[np.bool_] | None = None,
                         target_names: tuple[str, ...] | list[str] | None = None,
                         quiet: bool = True, timings: dict[str, float] | None = None) -> ChamberLayout:
    """Run the whole chamber construction (see the module docstring).

    Args:
        rest_vertices: ``(n, 3) float64`` m.
        faces: ``(f, 3) int64``.
        targets: K ``(n, 3)`` m with the same connectivity.
        params: thresholds.
        fixed: optional ``(n,) bool`` extra anchored vertices.
        target_names: names for messages and files.
        quiet: no progress bar.
        timings: if given, filled with the seconds spent per stage.

    Raises:
        InputError: bad inputs. RefusedError: the targets cannot be realized pneumatically.
    """
    import time

    from ...mesh import tetrahedralize
    from .rigid import tet_adjacency

    clock = [time.perf_counter()]

    def lap(stage: str) -> None:
        now = time.perf_counter()
        if timings is not None:
            timings[stage] = now - clock[0]
        clock[0] = now

    rest = np.ascontiguousarray(rest_vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    targets = tuple(np.ascontiguousarray(t, dtype=np.float64) for t in targets)
    names = tuple(target_names) if target_names is not None else tuple(f"target_{k}" for k in range(len(targets)))
    validate_inputs(rest, faces, targets, target_names=names)
    anchored = anchored_vertices(rest, targets, params.anchor_tolerance, fixed)
    violated_share = check_strain_directions(rest, targets, faces, params)
    lap("validate")
    tet_mesh = split_unflipped_boundary_tets(
        tetrahedralize(rest, faces, max_volume=analysis_tet_volume(rest, faces, len(targets), params),
                       split_boundary_tets=False),
        len(rest), targets)
    lap("tetrahedralize")
    deformed = deform_to_targets(tet_mesh, targets, params, quiet=quiet, target_names=names)
    lap("deform")
    always_rigid, _ = always_rigid_tets(tet_mesh.vertices, deformed, tet_mesh.tets, rest, targets, faces, params)
    lap("rigid")
    rest_volumes = tet_mesh.volumes
    volume_changes = np.stack([_tet_volumes(x, tet_mesh.tets) - rest_volumes for x in deformed], axis=1)
    labels, chamber_volumes, relative = chamber_clusters(rest_volumes, volume_changes, tet_adjacency(tet_mesh.tets),
                                                         always_rigid, params)
    lap("clusters")
    surfaces, kept, clearance = build_chamber_surfaces(tet_mesh, labels, (rest, faces), params)
    lap("surfaces")
    dropped = tuple((float(chamber_volumes[i]), int(np.argmax(relative[i])))
                    for i in range(len(chamber_volumes)) if i not in kept)
    remap = np.full(len(chamber_volumes), LABEL_SOFT, dtype=np.int64)
    remap[kept] = np.arange(len(kept))
    labels = np.where(labels >= 0, remap[np.maximum(labels, 0)], labels)
    chamber_volumes, relative = chamber_volumes[kept], relative[kept]

    strain_fields = [chamber_strain_field(v, f, tet_mesh.vertices, tet_mesh.tets, deformed) for v, f in surfaces]
    lap("strain_field")
    return ChamberLayout(
        rest_vertices=rest, faces=faces, targets=targets, target_names=names, fixed=anchored, tet_mesh=tet_mesh,
        deformed=deformed, tet_label=labels, chamber_surfaces=tuple(surfaces),
        chamber_inflating_target=tuple(int(np.argmax(r)) for r in relative),
        chamber_rest_volumes=tuple(float(v) for v in chamber_volumes),
        chamber_volume_changes=tuple(np.asarray(r) for r in relative),
        chamber_strain_directions=tuple(d for d, _, _ in strain_fields),
        chamber_strain_eigenvalues=tuple(e for _, e, _ in strain_fields),
        chamber_strain_targets=tuple(t for _, _, t in strain_fields),
        min_wall_thickness=float(clearance), violated_share=violated_share, dropped_regions=dropped,
    )
