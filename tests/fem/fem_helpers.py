"""Helpers shared by the FEM tests (a uniquely named module: every test directory has a conftest)."""

from __future__ import annotations

import numpy as np

from pneu_ros.mesh import TetMesh


def random_deformation(mesh: TetMesh, scale: float, seed: int = 0) -> np.ndarray:
    """Rest positions plus a smooth random deformation that inverts no tet."""
    rng = np.random.default_rng(seed)
    a = np.eye(3) + scale * rng.normal(size=(3, 3))
    x = mesh.vertices @ a.T
    x += scale * 0.01 * np.sin(mesh.vertices[:, [1, 2, 0]] * 300.0)
    return x


def off_axis_rod(edge_length: float) -> tuple[TetMesh, np.ndarray, np.ndarray, np.ndarray]:
    """A bending case: a rod (R 8 mm, 60 mm long, bottom cap held) with one chamber (R 2.5 mm,
    40 mm long) 3 mm off its axis, so a 2.5 mm wall on the +x side. Inflating it lengthens that
    side and bends the rod towards -x. Returns ``(mesh, chamber faces, fixed mask, top-cap mask)``."""
    from pneu_ros.mesh import cylinder_surface, tetrahedralize

    outer_v, outer_f = cylinder_surface(0.008, 0.060, edge_length, center=(0.0, 0.0, 0.030))
    inner_v, inner_f = cylinder_surface(0.0025, 0.040, edge_length, center=(0.003, 0.0, 0.030))
    mesh = tetrahedralize(outer_v, outer_f, holes=[(inner_v, inner_f)])
    z = mesh.vertices[:, 2]
    return mesh, inner_f + len(outer_v), z <= z.min() + 1e-9, z >= z.max() - 1e-9
