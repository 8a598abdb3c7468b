"""The implicit-function Jacobian (Appendix A) against central finite differences."""

import dataclasses

import numpy as np
import pytest

from pneu_ros.fem.params import FemParams
from pneu_ros.optimize import OptimizeParams, design_problem
from pneu_ros.optimize.palette import load_palette
from pneu_ros.optimize.problem import PneumaticObjective
from pneu_ros.optimize.strength import stretch_limit


def _central_differences(objective: PneumaticObjective, state, rows, h: float = 1e-5) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Central differences of ``rows(state) (r,)`` over every unknown: ``(r, n_unknowns)``."""
    columns = []
    for column in range(objective.n_unknowns):
        step = np.zeros(objective.n_unknowns)
        step[column] = h
        plus, minus = objective.retract(state, step), objective.retract(state, -step)
        assert plus is not None and minus is not None
        columns.append((rows(plus) - rows(minus)) / (2 * h))
    return np.column_stack(columns)


@pytest.mark.parametrize("anchored", [True, False], ids=["anchored", "floating"])
@pytest.mark.parametrize("law", ["linear", "log-linear"])
def test_jacobian_matches_finite_differences(small_design, anchored: bool, law: str) -> None:
    design, fixed = small_design
    params = OptimizeParams(interpolation=law)
    problem = design_problem(design, params, fixed=fixed)
    if not anchored:
        problem = dataclasses.replace(problem, fixed=None)
    objective = PneumaticObjective(problem, params, FemParams(newton_tolerance=1e-10))
    rng = np.random.default_rng(1)
    k = objective.n_targets
    rotation = np.tile(np.eye(3), (k, 1, 1))
    state = objective.solve_state(rng.normal(size=objective.n_groups), np.full((k, 1), 0.1), rotation,
                                  np.zeros((k, 3)))
    assert state is not None
    jacobian = objective.jacobian(state)
    numeric = _central_differences(objective, state, lambda s: np.concatenate(objective.residuals(s)))
    assert np.abs(numeric).max() > 0
    # Every kind of unknown moves the shape: materials, the pressure and (floating) the placement.
    assert np.all(np.linalg.norm(numeric, axis=0) > 0)
    error = np.linalg.norm(jacobian - numeric) / np.linalg.norm(numeric)
    assert error <= 1e-5


def test_the_reused_newton_factorization_gives_the_gauss_newton_model(small_design) -> None:
    """linearize() takes the Jacobian from the equilibrium solve's last Newton factorization;
    its J^T J and J^T r must match those of the exact Jacobian closely."""
    design, fixed = small_design
    params = OptimizeParams()
    problem = design_problem(design, params, fixed=fixed)
    objective = PneumaticObjective(problem, params)
    rng = np.random.default_rng(2)
    state = objective.solve_state(rng.normal(size=objective.n_groups), np.full((1, 1), 0.3), np.eye(3)[None],
                                  np.zeros((1, 3)))
    assert state is not None and state.factors[0] is not None  # the reuse path is taken
    linearization, residuals = objective.linearize(state)
    exact = objective.jacobian(state)
    r = np.concatenate(residuals)
    gradient = exact.T @ r
    assert np.linalg.norm(linearization.gradient - gradient) <= 1e-4 * np.linalg.norm(gradient)
    assert np.linalg.norm(linearization.hessian - exact.T @ exact) <= 1e-4 * np.linalg.norm(exact.T @ exact)


def test_the_strength_rows_match_finite_differences(small_design) -> None:
    """The strength penalty's rows (stretch through the equilibrium, and the allowed stretch's own
    dependence on the moduli) against central differences, on the base state's over-stretched tets."""
    design, fixed = small_design
    params = OptimizeParams(strength_weight=1.0)
    # A factor of 60 makes 20 tets over-stretched at 0.1 E_soft.
    problem = design_problem(design, params, fixed=fixed, stretch_limit=stretch_limit(load_palette(), 60.0))
    objective = PneumaticObjective(problem, params, FemParams(newton_tolerance=1e-10))
    rng = np.random.default_rng(1)
    state = objective.solve_state(rng.normal(size=objective.n_groups), np.full((1, 1), 0.1), np.eye(3)[None],
                                  np.zeros((1, 3)))
    assert state is not None
    tets, residual, _, _ = objective.strength_rows(state, 0)
    assert len(tets) > 0 and np.all(residual > 0)
    jacobian = objective.jacobian(state)[objective.n_match:]
    assert jacobian.shape[0] == len(tets)
    numeric = _central_differences(objective, state, lambda s: objective.strength_rows(s, 0, tets=tets)[1])
    # Materials and the pressure both move the stretch.
    assert np.all(np.linalg.norm(numeric[:, : objective.n_groups + 1], axis=0) > 0)
    error = np.linalg.norm(jacobian - numeric) / np.linalg.norm(numeric)
    assert error <= 1e-5
