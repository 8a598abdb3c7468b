"""Small design meshes built here, independent of the chamber and frame stages, for the optimizer's
tests and benchmarks (tests/optimize/conftest.py, benchmarks/bench_target*.py).

A closed cylinder (radius 10 mm, height 30 mm) with one or two cylindrical chamber holes; the
tets of the wall shell around each chamber are grouped by angular (and height) sectors, standing
in for frame groups. The top cap is rigid and the bottom cap anchored.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pneu_ros.design.design_mesh import DesignMesh
from pneu_ros.mesh import cylinder_surface, tetrahedralize

MM = 1e-3


RADIUS, HEIGHT = 10 * MM, 30 * MM


def _cylinder_polar(mesh, n_angles: int):  # type: ignore[no-untyped-def]
    """Per tet: centroid ``(m, 3)`` m, distance from the axis ``(m,)`` m, angular sector ``(m,)``."""
    centroid = mesh.vertices[mesh.tets].mean(axis=1)
    r = np.linalg.norm(centroid[:, :2], axis=1)
    angle = np.arctan2(centroid[:, 1], centroid[:, 0])
    sector = np.floor((angle + np.pi) / (2 * np.pi) * n_angles).astype(np.int64) % n_angles
    return centroid, r, sector


def _cylinder_design(mesh, outer_v: np.ndarray, outer_f: np.ndarray, chamber_faces: tuple[np.ndarray, ...],
                     group: np.ndarray, target_names: tuple[str, ...]) -> tuple[DesignMesh, np.ndarray]:
    """The design of the cylinder from its mesh and its shell groups (``-1`` outside the shells):
    groups renumbered 0..G-1, a rigid top cap, the bottom cap anchored."""
    centroid = mesh.vertices[mesh.tets].mean(axis=1)
    shell = group >= 0
    used, group[shell] = np.unique(group[shell], return_inverse=True)
    kind = np.where(shell, 2, 0).astype(np.int8)
    top = mesh.vertices[:, 2] > HEIGHT / 2 - 1e-9
    kind[np.all(top[mesh.tets], axis=1) | (centroid[:, 2] > HEIGHT / 2 - 2 * MM)] = 1
    group[kind == 1] = -1
    fixed = outer_v[:, 2] < -HEIGHT / 2 + 1e-9
    design = DesignMesh(mesh=mesh, tet_kind=kind, tet_group=group, n_groups=int(len(used)),
                        chamber_faces=chamber_faces, outer_faces=outer_f,
                        targets=tuple(outer_v.copy() for _ in target_names), target_names=target_names,
                        chamber_names=tuple(f"chamber_{i}" for i in range(len(chamber_faces))))
    return design, fixed


def sector_design(n_angles: int = 6, n_levels: int = 3, edge: float = 3.5 * MM) -> tuple[DesignMesh, np.ndarray]:
    """``(design, fixed (n_outer,) bool)``: cylinder with one chamber and sector groups."""
    outer_v, outer_f = cylinder_surface(RADIUS, HEIGHT, edge)
    hole_v, hole_f = cylinder_surface(5 * MM, 16 * MM, 0.8 * edge)
    mesh = tetrahedralize(outer_v, outer_f, holes=[(hole_v, hole_f)], max_volume=edge**3 / 6)
    n_outer = len(outer_v)
    hole_ids = np.arange(n_outer, n_outer + len(hole_v))
    centroid, r, sector = _cylinder_polar(mesh, n_angles)
    shell = (r > 5 * MM) & (r < 7.5 * MM) & (np.abs(centroid[:, 2]) < 8 * MM)
    level = np.clip(np.floor((centroid[:, 2] + 8 * MM) / (16 * MM) * n_levels).astype(np.int64), 0, n_levels - 1)
    group = np.where(shell, sector * n_levels + level, -1)
    return _cylinder_design(mesh, outer_v, outer_f, (hole_ids[hole_f],), group, ("target",))


def two_chamber_design(n_angles: int = 6, edge: float = 3.5 * MM) -> tuple[DesignMesh, np.ndarray]:
    """``(design, fixed)``: the same cylinder with two chambers stacked along z (each 5 mm in
    radius and 7 mm high, 3 mm apart); each chamber's wall shell is grouped by angular sector.
    The bottom cap is anchored. Inflating the lower or the upper chamber gives two different poses."""
    outer_v, outer_f = cylinder_surface(RADIUS, HEIGHT, edge)
    centres = (-5 * MM, 5 * MM)
    holes = [cylinder_surface(5 * MM, 7 * MM, 0.8 * edge, center=(0.0, 0.0, z)) for z in centres]
    mesh = tetrahedralize(outer_v, outer_f, holes=holes, max_volume=edge**3 / 6)
    chamber_faces, first = [], len(outer_v)
    for hole_v, hole_f in holes:
        # TetGen keeps the input vertices first, in order: outer surface, then each hole.
        assert np.allclose(mesh.vertices[first:first + len(hole_v)], hole_v)
        chamber_faces.append(np.arange(first, first + len(hole_v))[hole_f])
        first += len(hole_v)
    centroid, r, sector = _cylinder_polar(mesh, n_angles)
    group = np.full(len(mesh.tets), -1, dtype=np.int64)
    for k, z in enumerate(centres):
        shell = (r > 5 * MM) & (r < 7.5 * MM) & (np.abs(centroid[:, 2] - z) < 3.5 * MM)
        group[shell] = k * n_angles + sector[shell]
    return _cylinder_design(mesh, outer_v, outer_f, tuple(chamber_faces), group, ("lower", "upper"))


def with_known_targets(problem, params, logits: np.ndarray, pressures: np.ndarray):  # type: ignore[no-untyped-def]
    """``problem`` with its targets replaced by a known design's equilibria: material logits
    ``(G,)`` and scaled pressures ``pressures (K, C)`` (p / E_soft), no rigid motion."""
    from pneu_ros.optimize.problem import PneumaticObjective

    objective = PneumaticObjective(problem, dataclasses.replace(params, target_processes=1))
    n_targets = len(pressures)
    known = objective.solve_state(logits, pressures, np.tile(np.eye(3), (n_targets, 1, 1)), np.zeros((n_targets, 3)))
    if known is None:
        raise RuntimeError("the known design has no equilibrium")
    return dataclasses.replace(problem, targets=tuple(e.x[: problem.n_outer] for e in known.equilibria))
