"""Newton equilibrium under chamber pressure: reference sphere, convergence, supports, errors."""

from __future__ import annotations

import numpy as np
import pytest
from radial_sphere import inflate_sphere

from pneu_ros.config import build_params, load_design_config
from pneu_ros.errors import InputError
from pneu_ros.fem import (ElasticModel, EquilibriumSolver, FemParams, chamber_volume, lame_parameters,
                          solve_equilibrium)
from pneu_ros.mesh import TetMesh, sphere_surface, tetrahedralize


@pytest.fixture(scope="module")
def thick_sphere() -> tuple[TetMesh, np.ndarray]:
    # About 20k tets: a 10 mm ball with a 7.5 mm cavity, both icospheres of subdivision 4.
    outer_v, outer_f = sphere_surface(10e-3, 4)
    inner_v, inner_f = sphere_surface(7.5e-3, 4)
    mesh = tetrahedralize(outer_v, outer_f, holes=[(inner_v, inner_f)])
    assert 18_000 <= mesh.n_tets <= 26_000
    return mesh, inner_f + len(outer_v)


def _sphere_error(thick_sphere: tuple[TetMesh, np.ndarray], nu: float, element: str) -> float:
    """Relative error of the FEM cavity's volume change against the radial 1-D reference."""
    mesh, chamber = thick_sphere
    inner, outer, youngs = 7.5e-3, 10e-3, 1.0e5
    pressure = 0.05 * youngs
    result = solve_equilibrium(ElasticModel(mesh, youngs, nu, element=element), [chamber], [pressure])
    assert result.converged
    rest_volume = chamber_volume(mesh.vertices, chamber)
    mu, lam = lame_parameters(youngs, nu, "paper")
    deformed_radius = inflate_sphere(inner, outer, pressure, float(mu), float(lam))
    reference_change = (deformed_radius**3 - inner**3) / inner**3  # relative: removes faceting
    assert reference_change > 0.2  # well into the nonlinear range
    fem_change = (result.chamber_volumes[0] - rest_volume) / rest_volume
    return (fem_change - reference_change) / reference_change


@pytest.mark.parametrize("nu", [0.3, 0.45, 0.49])
def test_thick_walled_sphere_matches_the_radial_reference(thick_sphere: tuple[TetMesh, np.ndarray],
                                                          nu: float) -> None:
    # The default (nodal-pressure, partition patches) element at palette-like ν: measured
    # -2.0 %, -2.8 %, -4.0 % at 23.5k tets (star patches: -1.7 %, -2.1 %, -2.8 %; the linear tet
    # -2.5 %, -5.1 %, -12.3 %). What remains is the constant-strain tet's deviatoric error.
    assert abs(_sphere_error(thick_sphere, nu, "nodal_pressure")) < 0.05


def test_the_linear_tet_locks_at_the_palettes_poisson_ratio(thick_sphere: tuple[TetMesh, np.ndarray]) -> None:
    # Why the default changed: on the same mesh the paper's linear tet inflates 12 % too little at ν 0.49.
    assert _sphere_error(thick_sphere, 0.49, "linear") < -0.08


def test_radial_reference_reduces_to_lame_for_small_pressure() -> None:
    inner, outer, youngs, nu = 5e-3, 10e-3, 1e5, 0.3
    mu, lam = lame_parameters(youngs, nu, "paper")
    mu, lam = float(mu), float(lam)
    e_linear = mu * (3 * lam + 2 * mu) / (lam + mu)
    nu_linear = lam / (2 * (lam + mu))
    p = 1e-5 * youngs
    u = p * inner**3 / (e_linear * (outer**3 - inner**3)) * ((1 - 2 * nu_linear) * inner
                                                              + (1 + nu_linear) * outer**3 / (2 * inner**2))
    assert inflate_sphere(inner, outer, p, mu, lam) - inner == pytest.approx(u, rel=1e-3)


def test_newton_converges_quadratically(hollow_ball: tuple[TetMesh, np.ndarray]) -> None:
    mesh, chamber = hollow_ball
    result = solve_equilibrium(ElasticModel(mesh, 1e5, 0.45), [chamber], [3e4],
                               params=FemParams(newton_tolerance=1e-13))
    assert result.converged
    history = np.array(result.residual_history)
    assert history[-1] < 1e-13
    # Once in the basin (residual < 1e-2), r_{k+1} <= C r_k^2 with a modest C, for every step
    # that lands above the round-off floor; linear convergence would need C ~ 1/r_k.
    before, after = history[:-1], history[1:]
    pairs = (before < 1e-2) & (after > 1e-12)
    assert pairs.sum() >= 2
    assert np.all(after[pairs] <= 100 * before[pairs] ** 2)


@pytest.mark.parametrize("strategy", ["identity", "project"])
def test_both_positive_definite_strategies_reach_the_same_equilibrium(
        hollow_ball: tuple[TetMesh, np.ndarray], strategy: str) -> None:
    mesh, chamber = hollow_ball
    model = ElasticModel(mesh, 1e5, 0.45)
    reference = solve_equilibrium(model, [chamber], [4e4])
    result = solve_equilibrium(model, [chamber], [4e4], params=FemParams(pd_strategy=strategy))
    assert result.converged
    assert np.all(model.det_f(result.x) > 0)
    np.testing.assert_allclose(result.x, reference.x, atol=1e-9)


def test_warm_start_and_zero_load(hollow_ball: tuple[TetMesh, np.ndarray]) -> None:
    mesh, chamber = hollow_ball
    solver = EquilibriumSolver(ElasticModel(mesh, 1e5, 0.45), [chamber])
    at_rest = solver.solve([0.0])
    assert at_rest.converged and at_rest.newton_iterations == 0
    np.testing.assert_allclose(at_rest.x, mesh.vertices, atol=1e-15)
    cold = solver.solve([2e4])
    warm = solver.solve([2e4], x0=cold.x)
    assert warm.converged and warm.newton_iterations <= 1
    nearby = solver.solve([2.2e4], x0=cold.x)
    assert nearby.converged and nearby.newton_iterations < cold.newton_iterations
    assert solver.linear_solver.n_analyses == 1  # one symbolic analysis for every solve


def test_free_body_has_no_rigid_drift_and_no_support_reactions(hollow_ball: tuple[TetMesh, np.ndarray]) -> None:
    mesh, chamber = hollow_ball
    solver = EquilibriumSolver(ElasticModel(mesh, 1e5, 0.45), [chamber])
    result = solver.solve([3e4])
    assert result.converged
    elastic, pressure = solver.forces(result.x, [3e4])
    # The full residual, supports included, vanishes: the 3-2-1 support carries no load.
    assert np.linalg.norm(elastic - pressure) <= 1e-7 * np.linalg.norm(pressure)
    np.testing.assert_allclose(result.x.mean(axis=0), mesh.vertices.mean(axis=0), atol=1e-9)
    # A pressurised sphere grows radially: the chamber volume increases.
    assert result.chamber_volumes[0] > chamber_volume(mesh.vertices, chamber)
    assert result.energy > 0 and result.system_energy < 0


def test_fixed_vertices_stay_put(hollow_ball: tuple[TetMesh, np.ndarray]) -> None:
    mesh, chamber = hollow_ball
    fixed = mesh.vertices[:, 2] < -0.008
    assert fixed.sum() > 3
    result = solve_equilibrium(ElasticModel(mesh, 1e5, 0.45), [chamber], [3e4], fixed=fixed)
    assert result.converged
    np.testing.assert_array_equal(result.x[fixed], mesh.vertices[fixed])
    assert np.abs(result.x[~fixed] - mesh.vertices[~fixed]).max() > 1e-5


def test_load_steps_give_the_same_answer(hollow_ball: tuple[TetMesh, np.ndarray]) -> None:
    mesh, chamber = hollow_ball
    model = ElasticModel(mesh, 1e5, 0.45)
    one = solve_equilibrium(model, [chamber], [4e4])
    stepped = solve_equilibrium(model, [chamber], [4e4], params=FemParams(load_steps=3))
    assert stepped.converged
    np.testing.assert_allclose(stepped.x, one.x, atol=1e-9)


def test_errors(hollow_ball: tuple[TetMesh, np.ndarray]) -> None:
    mesh, chamber = hollow_ball
    model = ElasticModel(mesh, 1e5, 0.45)
    with pytest.raises(InputError, match="pressures"):
        solve_equilibrium(model, [chamber], [1.0, 2.0])
    with pytest.raises(InputError, match="pressures"):
        solve_equilibrium(model, [chamber], [np.nan])
    with pytest.raises(InputError, match="fixed"):
        solve_equilibrium(model, [chamber], [1.0], fixed=np.zeros(3, dtype=bool))
    with pytest.raises(InputError, match="x0"):
        solve_equilibrium(model, [chamber], [1.0], x0=mesh.vertices * np.array([1, 1, -1]))
    with pytest.raises(InputError, match="chamber 0 faces"):
        solve_equilibrium(model, [chamber[1:]], [1.0])


def test_config_section_equals_the_dataclass_defaults() -> None:
    assert build_params(FemParams, load_design_config()["fem"], "fem") == FemParams()
    with pytest.raises(InputError, match="fem"):
        build_params(FemParams, {"newton_tolerance": "small"}, "fem")
    with pytest.raises(InputError, match="unknown"):
        build_params(FemParams, {"tolerance": 1e-3}, "fem")
    with pytest.raises(InputError, match="pd_strategy"):
        FemParams(pd_strategy="magic")
    with pytest.raises(InputError, match="lame"):
        FemParams(lame="other")


def test_system_hessian_and_free_block_factorization(hollow_ball: tuple[TetMesh, np.ndarray]) -> None:
    mesh, chamber = hollow_ball
    solver = EquilibriumSolver(ElasticModel(mesh, 1e5, 0.45), [chamber])
    pressures = [3e4]
    x = solver.solve(pressures).x
    rng = np.random.default_rng(0)
    direction = rng.normal(size=x.size) * 1e-4
    h = 1e-3

    def residual(y: np.ndarray) -> np.ndarray:
        elastic, pressure = solver.forces(y, pressures)
        return elastic - pressure

    fd = (residual(x.ravel() + h * direction) - residual(x.ravel() - h * direction)) / (2 * h)
    hessian = solver.system_hessian(x, pressures)
    np.testing.assert_allclose(hessian @ direction, fd, atol=1e-6 * np.abs(fd).max())
    free = solver.free_dofs
    factor = solver.factorize_at(x, pressures)
    rhs = rng.normal(size=(len(free), 2))
    np.testing.assert_allclose(hessian[free][:, free] @ factor.solve(rhs), rhs, atol=1e-8 * np.abs(rhs).max())


def test_pressure_tangent_matches_finite_differences_and_predicts_the_next_equilibrium(
        hollow_ball: tuple[TetMesh, np.ndarray]) -> None:
    mesh, chamber = hollow_ball
    fixed = mesh.vertices[:, 2] < -0.008
    solver = EquilibriumSolver(ElasticModel(mesh, 1e5, 0.45), [chamber], fixed)
    tight = FemParams(newton_tolerance=1e-11)
    p, dp = 2e4, 20.0
    x = solver.solve([p], params=tight).x
    tangent = solver.pressure_tangent(x, [p], [1.0])
    assert tangent.shape == x.shape and not tangent[fixed].any()
    central = (solver.solve([p + dp], x, tight).x - solver.solve([p - dp], x, tight).x) / (2 * dp)
    np.testing.assert_allclose(tangent, central, atol=1e-5 * np.abs(central).max())
    # The predictor of a pressure sweep: far closer to the next equilibrium than the last one
    # (measured 0.07 of the distance on this 25 % step).
    step = 5e3
    following = solver.solve([p + step], x, tight).x
    assert np.abs(x + step * tangent - following).max() < 0.15 * np.abs(x - following).max()


def test_a_newton_step_never_shrinks_a_tet_below_the_det_floor(hollow_ball: tuple[TetMesh, np.ndarray]) -> None:
    mesh, chamber = hollow_ball
    # The linear element: its first full step at this pressure crushes a tet (the nodal-pressure
    # element's softer volume response does not), and the floor is the line search's, not the element's.
    model = ElasticModel(mesh, 1e5, 0.45, element="linear")
    # A large pressure: the first full Newton step from rest (the linear solution) overshoots.
    one_step = dict(max_newton_iterations=1, newton_tolerance=1e-14)
    free_run = solve_equilibrium(model, [chamber], [2e5], params=FemParams(max_det_shrink=0.0, **one_step))
    limited = solve_equilibrium(model, [chamber], [2e5], params=FemParams(**one_step))
    assert limited.newton_iterations == free_run.newton_iterations == 1
    # det F of the rest shape is 1 (rigid alignment afterwards does not change it).
    assert model.det_f(free_run.x).min() < 0.25  # premise: without the floor the step crushes some tet
    assert model.det_f(limited.x).min() >= 0.25 - 1e-12
    with pytest.raises(InputError, match="max_det_shrink"):
        FemParams(max_det_shrink=1.0)
