"""Recovery: a target made by simulating a known design is reached from rest + target alone."""

import dataclasses

import numpy as np

from pneu_ros.optimize import OptimizeParams, design_problem, optimize_problem
from pneu_ros.optimize.materials import sigmoid
from pneu_ros.optimize.problem import PneumaticObjective


def _known_target_problem(small_design, params: OptimizeParams):
    """The small design's problem with a target made by simulating a known design."""
    design, fixed = small_design
    problem = design_problem(design, params, fixed=fixed)
    objective = PneumaticObjective(problem, params)
    rng = np.random.default_rng(7)
    true_logits = rng.uniform(-3.0, 0.0, size=objective.n_groups)
    true_pressure = 0.5 * params.youngs_modulus_soft  # half of E_soft (505 kPa by default)
    known = objective.solve_state(true_logits, np.array([[true_pressure / objective.pressure_scale]]),
                                  np.eye(3)[None], np.zeros((1, 3)))
    assert known is not None
    target = known.equilibria[0].x[: problem.n_outer]
    moved = np.linalg.norm(target - design.mesh.vertices[: problem.n_outer], axis=1).max()
    assert moved > 5e-3 * objective.length  # a real deformation, not a rest-shape match
    return dataclasses.replace(problem, targets=(target,)), true_logits, true_pressure


def test_known_design_is_recovered_to_hausdorff_1e_3(small_design) -> None:
    params = OptimizeParams(max_iterations=30, hausdorff_samples=4000)
    problem, true_logits, true_pressure = _known_target_problem(small_design, params)
    result = optimize_problem(problem, params, quiet=True)
    start = result.log[0]["hausdorff"][0]
    assert start > 5e-3
    assert result.hausdorff[0] <= 1e-3
    assert result.iterations < params.max_iterations
    # The log is monotone: only steps that lower the objective are accepted.
    objectives = [entry["objective"] for entry in result.log]
    assert all(b < a for a, b in zip(objectives, objectives[1:]))
    assert result.pressures[0, 0] > 0
    assert np.all((result.beta > 0) & (result.beta < 1))
    # The known design is (nearly) optimal, so the search ends near its pressure and β: the
    # α energy term and the weak effect of stiff groups on the shape allow small differences.
    assert abs(result.pressures[0, 0] - true_pressure) < 0.05 * true_pressure
    assert float(np.median(np.abs(result.beta - sigmoid(true_logits)))) < 0.05


def test_designed_pressure_never_exceeds_max_pressure(small_design) -> None:
    # The target needs 505 kPa; a 300 kPa supply bound must hold, be reached, and cost accuracy.
    params = OptimizeParams(max_iterations=30, hausdorff_samples=4000, max_pressure=3.0e5)
    problem, _, true_pressure = _known_target_problem(small_design, params)
    assert true_pressure > params.max_pressure
    result = optimize_problem(problem, params, quiet=True)
    pressures = [entry["pressures"][0][0] for entry in result.log]
    assert max(pressures) <= params.max_pressure * (1 + 1e-12)
    assert result.pressures[0, 0] == np.float64(params.max_pressure)
    assert result.hausdorff[0] > 1e-3
