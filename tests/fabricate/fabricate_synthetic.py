"""A small synthetic designed object for the fabrication tests (no optimizer needed).

A cylinder (radius 12 mm, height 36 mm) with one spherical chamber (radius 5 mm); a rigid cap
at the top; frame-like struts around the chamber (every other of twelve sectors of a shell, split in
two halves: twelve groups) with moduli spread between the soft and stiff material; the target is the continuous
design simulated under 20 kPa, so that the continuous design matches it exactly.
"""

from __future__ import annotations

import functools

import numpy as np

from pneu_ros.fabricate import FabricationInput
from pneu_ros.mesh import cylinder_surface, sphere_surface, tetrahedralize

PRESSURE = 8.0e4  # Pa gauge
E_SOFT, E_STIFF = 1.0e6, 2.5e9


def synthetic_parts(seed: int = 0, max_edge: float = 3.0e-3):
    vertices, faces = cylinder_surface(0.012, 0.036, max_edge)
    chamber_vertices, chamber_faces = sphere_surface(0.005, 2, center=(0.0, 0.0, -0.002))
    mesh = tetrahedralize(vertices, faces, holes=[(chamber_vertices, chamber_faces)],
                          max_volume=max_edge ** 3 / 6 * 1.5)
    centroid = mesh.vertices[mesh.tets].mean(axis=1)
    radius = np.linalg.norm(centroid - np.array([0.0, 0.0, -0.002]), axis=1)
    kind = np.zeros(mesh.n_tets, dtype=np.int64)
    kind[centroid[:, 2] > 0.011] = 1
    angle = np.arctan2(centroid[:, 1], centroid[:, 0])
    sector = np.floor((angle + np.pi) / (2 * np.pi) * 12).astype(np.int64) % 12
    # Struts: every other sector of a shell around the chamber, so that soft windows can bulge.
    shell = (radius < 0.0085) & (kind == 0) & (sector % 2 == 0)
    kind[shell] = 2
    group = np.full(mesh.n_tets, -1, dtype=np.int64)
    group[shell] = sector[shell] // 2 + 6 * (centroid[shell, 2] > -0.002)
    beta = np.random.default_rng(seed).uniform(0.0, 0.5, 12)
    youngs = np.full(mesh.n_tets, E_SOFT)
    youngs[kind == 1] = E_STIFF
    youngs[shell] = (E_SOFT ** (1 - beta) * E_STIFF ** beta)[group[shell]]
    components = mesh.boundary_components()
    return mesh, youngs, kind, group, components[0], components[1], len(vertices)


@functools.lru_cache(maxsize=4)
def synthetic_design(with_targets: bool = True, seed: int = 0) -> FabricationInput:
    mesh, youngs, kind, group, outer, chamber, n_outer = synthetic_parts(seed)
    design = FabricationInput(mesh=mesh, youngs_modulus=youngs, tet_kind=kind, tet_group=group,
                              chamber_faces=(chamber,), outer_faces=outer, name="synthetic cylinder")
    if not with_targets:
        return design
    from pneu_ros.fabricate import fem_shape_solver

    pressures = (np.array([PRESSURE]),)
    probe = FabricationInput(mesh=mesh, youngs_modulus=youngs, tet_kind=kind, tet_group=group,
                             chamber_faces=(chamber,), outer_faces=outer, pressures=pressures,
                             targets=(mesh.vertices[:n_outer],))
    target = fem_shape_solver(probe)(youngs, np.full(mesh.n_tets, probe.poisson_ratio))[0][:n_outer]
    return FabricationInput(mesh=mesh, youngs_modulus=youngs, tet_kind=kind, tet_group=group,
                            chamber_faces=(chamber,), outer_faces=outer, pressures=pressures, targets=(target,),
                            target_names=("inflate",), chamber_names=("chamber",), name="synthetic cylinder")


def write_synthetic_bundle(directory, design: FabricationInput, hausdorff: float = 1e-3) -> None:
    """Write ``design`` as a ``pneu design`` directory: design.json, simulation.npz (with the
    targets as ``targets_<j>``), frame/ (the design mesh, with the targets too)."""
    import json
    from pathlib import Path

    from pneu_ros.design.design_mesh import DesignMesh

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    mesh = design.mesh
    n_outer = design.n_outer_vertices
    arrays = {
        "vertices": mesh.vertices, "tets": mesh.tets, "region": mesh.region,
        "youngs_modulus": design.youngs_modulus, "poisson_ratio": np.array(design.poisson_ratio),
        "lame": np.array(design.lame), "element": np.array(design.element), "outer_faces": design.outer_faces,
        "n_outer": np.array(n_outer),
        "fixed": np.zeros(mesh.n_vertices, dtype=bool), "tet_kind": design.tet_kind, "tet_group": design.tet_group,
        "n_chambers": np.array(len(design.chamber_faces)), "pressures": np.array(design.pressures),
    }
    for i, faces in enumerate(design.chamber_faces):
        arrays[f"chamber_faces_{i}"] = faces
    for j, target in enumerate(design.targets):
        arrays[f"targets_{j}"] = np.asarray(target)[:n_outer]
    np.savez_compressed(d / "simulation.npz", **arrays)
    content = {"format": "pneu_ros design bundle 1", "chamber_names": list(design.chamber_names),
               "target_names": list(design.target_names), "pressures": [list(map(float, p)) for p in design.pressures],
               "table1": {"hausdorff": [hausdorff] * len(design.targets)}}
    (d / "design.json").write_text(json.dumps(content))
    n_groups = int(np.max(design.tet_group)) + 1
    DesignMesh(mesh=mesh, tet_kind=np.asarray(design.tet_kind, dtype=np.int8), tet_group=design.tet_group,
               n_groups=n_groups, chamber_faces=design.chamber_faces, outer_faces=design.outer_faces,
               targets=design.targets, target_names=design.target_names,
               chamber_names=design.chamber_names).save(d / "frame")


@functools.lru_cache(maxsize=2)
def two_chamber_design(max_edge: float = 3.0e-3) -> FabricationInput:
    """A cylinder (radius 12 mm, height 36 mm) with two spherical chambers (radius 4.5 mm) stacked
    on its axis 14 mm apart, soft but for a rigid band between them; no targets."""
    vertices, faces = cylinder_surface(0.012, 0.036, max_edge)
    holes = [sphere_surface(0.0045, 2, center=(0.0, 0.0, z)) for z in (-0.007, 0.007)]
    mesh = tetrahedralize(vertices, faces, holes=holes, max_volume=max_edge ** 3 / 6 * 1.5)
    centroid = mesh.vertices[mesh.tets].mean(axis=1)
    kind = np.where(np.abs(centroid[:, 2]) < 0.002, 1, 0).astype(np.int64)
    youngs = np.where(kind == 1, E_STIFF, E_SOFT)
    components = mesh.boundary_components()
    # Order the chambers by height (bottom first), whatever order TetGen gives their walls.
    chambers = sorted(components[1:], key=lambda f: float(mesh.vertices[np.unique(f), 2].mean()))
    return FabricationInput(mesh=mesh, youngs_modulus=youngs, tet_kind=kind, tet_group=np.full(mesh.n_tets, -1),
                            chamber_faces=tuple(chambers), outer_faces=components[0],
                            chamber_names=("bottom", "top"), name="two-chamber cylinder")
