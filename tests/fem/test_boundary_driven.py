"""Boundary-driven deformation: patch test, large bends needing untangling, errors."""

from __future__ import annotations

import numpy as np
import pytest

from pneu_ros.errors import InputError
from pneu_ros.fem import BoundaryDrivenSolver, ElasticModel, FemParams, laplacian_guess, solve_boundary_driven
from pneu_ros.mesh import cylinder_surface, signed_tet_volumes, tetrahedralize


@pytest.fixture(scope="module")
def rod():
    vertices, faces = cylinder_surface(0.01, 0.04, 0.003)
    mesh = tetrahedralize(vertices, faces)
    return mesh, len(vertices)


def test_affine_boundary_gives_an_affine_interior(rod) -> None:
    mesh, n_outer = rod
    f = np.array([[1.1, 0.2, 0.0], [0.0, 0.95, 0.1], [0.05, 0.0, 1.2]])
    target = mesh.vertices[:n_outer] @ f.T + 0.003
    result = solve_boundary_driven(ElasticModel(mesh, 1e5, 0.45), np.arange(n_outer), target)
    assert result.converged
    np.testing.assert_allclose(result.x, mesh.vertices @ f.T + 0.003, atol=1e-12)


def _bend(points: np.ndarray, curvature: float) -> np.ndarray:
    radius = 1.0 / curvature
    angle = curvature * points[:, 2]
    return np.column_stack([radius - (radius - points[:, 0]) * np.cos(angle), points[:, 1],
                            (radius - points[:, 0]) * np.sin(angle)])


def test_strong_bend_is_untangled_and_solved(rod) -> None:
    mesh, n_outer = rod
    model = ElasticModel(mesh, 1e5, 0.45)
    target = _bend(mesh.vertices[:n_outer], 40.0)  # 0.8 rad per 20 mm of a 20 mm-thick rod
    guess = laplacian_guess(model, np.arange(n_outer), target)
    assert np.any(model.det_f(guess) <= 0)  # the plain Laplacian guess inverts tets
    result = solve_boundary_driven(model, np.arange(n_outer), target)
    assert result.converged and result.initialization == "untangled"
    assert np.all(model.det_f(result.x) > 0)
    np.testing.assert_array_equal(result.x[:n_outer], target)
    gradient = model.gradient(result.x).reshape(-1, 3)
    assert np.abs(gradient[n_outer:]).max() <= 1e-6 * np.abs(gradient[:n_outer]).max()


def test_errors(rod) -> None:
    mesh, n_outer = rod
    model = ElasticModel(mesh, 1e5, 0.45)
    ids = np.arange(n_outer)
    with pytest.raises(InputError, match="boundary_positions"):
        solve_boundary_driven(model, ids, mesh.vertices[: n_outer - 1])
    with pytest.raises(InputError, match="boundary_ids"):
        solve_boundary_driven(model, ids + mesh.n_vertices, mesh.vertices[:n_outer])
    with pytest.raises(InputError, match="finite"):
        solve_boundary_driven(model, ids, np.full((n_outer, 3), np.nan))


def test_one_solver_for_many_targets_matches_separate_solves(rod) -> None:
    mesh, n_outer = rod
    model = ElasticModel(mesh, 1e5, 0.45)
    solver = BoundaryDrivenSolver(model, np.arange(n_outer))
    for curvature in (40.0, -25.0):
        target = _bend(mesh.vertices[:n_outer], curvature)
        reused = solver.solve(target)
        alone = solve_boundary_driven(model, np.arange(n_outer), target)
        assert reused.converged and reused.initialization == alone.initialization
        np.testing.assert_allclose(reused.x, alone.x, atol=1e-12)
    assert solver.equilibrium.linear_solver.n_analyses == 1  # one symbolic analysis for both


def test_a_target_that_flips_boundary_only_tets_is_reached() -> None:
    # The starfish of the user corpus: TetGen leaves tets of four surface vertices across its
    # nearly flat patches, and the hump target flips five of them. No interior vertex can undo
    # that; the solver leaves those tets out (their energy is constant) and reaches the target.
    from user_corpus import starfish

    shape = starfish()
    rest, target = 1e-3 * shape.rest, 1e-3 * shape.targets[0]
    mesh = tetrahedralize(rest, shape.faces, split_boundary_tets=False)
    boundary_ids = np.arange(len(rest))
    solver = BoundaryDrivenSolver(ElasticModel(mesh, 1e6, 0.45, element="linear"), boundary_ids)
    flipped = mesh.vertices.copy()
    flipped[boundary_ids] = target
    prescribed = solver.prescribed_tets
    assert np.sum(signed_tet_volumes(flipped, mesh.tets[prescribed]) <= 0) >= 1  # the case occurs
    result = solver.solve(target, FemParams(newton_tolerance=1e-6))
    assert result.converged
    np.testing.assert_allclose(result.x[boundary_ids], target)
    assert np.all(signed_tet_volumes(result.x, mesh.tets[~prescribed]) > 0)
