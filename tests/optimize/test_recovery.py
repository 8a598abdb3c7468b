"""Recovery: a target made by simulating a known design is reached from rest + target alone."""

import dataclasses

import numpy as np
import pytest
from cylinder_designs import with_known_targets

from pneu_ros.optimize import OptimizeParams, design_problem, optimize_problem
from pneu_ros.optimize.materials import logit, sigmoid
from pneu_ros.optimize.palette import load_palette
from pneu_ros.optimize.problem import PneumaticObjective
from pneu_ros.optimize.strength import stretch_limit


def _known_target_problem(small_design, params: OptimizeParams):
    """The small design's problem with a target made by simulating a known design."""
    design, fixed = small_design
    problem = design_problem(design, params, fixed=fixed)
    objective = PneumaticObjective(problem, params)
    rng = np.random.default_rng(7)
    true_logits = rng.uniform(-3.0, 0.0, size=objective.n_groups)
    true_pressure = 0.5 * params.youngs_modulus_soft  # half of E_soft (505 kPa by default)
    problem = with_known_targets(problem, params, true_logits, np.array([[true_pressure / objective.pressure_scale]]))
    moved = np.linalg.norm(problem.targets[0] - design.mesh.vertices[: problem.n_outer], axis=1).max()
    assert moved > 5e-3 * objective.length  # a real deformation, not a rest-shape match
    return problem, true_logits, true_pressure


def test_known_design_is_recovered_to_hausdorff_1e_3(small_design) -> None:
    params = OptimizeParams(max_iterations=30, hausdorff_samples=4000)
    problem, true_logits, true_pressure = _known_target_problem(small_design, params)
    result = optimize_problem(problem, params, quiet=True)
    start = result.log[0]["hausdorff"][0]
    assert start > 5e-3
    assert result.hausdorff[0] <= 1e-3
    assert result.iterations < params.max_iterations
    # It stops on the first step that gains less than the tolerance, and not before; the log
    # has each step's gain and the Gauss–Newton model's prediction for it.
    tolerance = params.relative_decrease_tolerance
    assert result.stop_reason == "relative decrease"
    assert result.log[-1]["decrease"] < tolerance
    assert all(entry["decrease"] >= tolerance and entry["predicted_decrease"] > 0 for entry in result.log[1:-1])
    # The log is monotone: only steps that lower the objective are accepted.
    objectives = [entry["objective"] for entry in result.log]
    # Consecutive pairs: the shifted list is one shorter by design.
    assert all(b < a for a, b in zip(objectives, objectives[1:], strict=False))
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


def test_two_targets_of_a_known_two_chamber_design_are_recovered_to_1e_3(small_two_chamber_design) -> None:
    """Issue 18: a known design simulated at two pressure sets (the lower chamber inflated, then
    the upper one) gives two targets; one design with one set of materials reaches both."""
    design, fixed = small_two_chamber_design
    params = OptimizeParams(max_iterations=40, hausdorff_samples=4000)
    problem = design_problem(design, params, fixed=fixed)
    objective = PneumaticObjective(problem, params)
    rng = np.random.default_rng(11)
    # Softer shells than the one-chamber test's: the upper chamber sits under the rigid cap and
    # would move the surface by less than 5e-3 of the diagonal.
    true_logits = rng.uniform(-6.0, -2.0, size=objective.n_groups)
    true_pressures = np.array([[0.5, 0.0], [0.0, 0.5]])  # p / E_soft per target and chamber
    problem = with_known_targets(problem, params, true_logits, true_pressures)
    targets = problem.targets
    rest = design.mesh.vertices[: problem.n_outer]
    assert all(np.linalg.norm(t - rest, axis=1).max() > 5e-3 * objective.length for t in targets)
    assert np.linalg.norm(targets[0] - targets[1], axis=1).max() > 5e-3 * objective.length  # two poses
    result = optimize_problem(problem, params, quiet=True)
    assert min(result.log[0]["hausdorff"]) > 5e-3
    assert max(result.hausdorff) <= 1e-3, result.hausdorff
    # Each target is reached by inflating its own chamber.
    pressures = result.pressures / params.youngs_modulus_soft
    assert pressures[0, 0] > 4 * pressures[0, 1] and pressures[1, 1] > 4 * pressures[1, 0], pressures


def test_the_strength_limit_trades_accuracy_for_a_design_within_the_limits(small_design) -> None:
    """The known design stretches 7 tets beyond the palette's limits at a safety factor of 8; with
    the penalty on, the optimizer gives up some accuracy (a lower pressure) to keep them within."""
    params = OptimizeParams(max_iterations=30, hausdorff_samples=4000)
    problem, _, true_pressure = _known_target_problem(small_design, params)
    limited = dataclasses.replace(problem, stretch_limit=stretch_limit(load_palette(), 8.0))
    judge = PneumaticObjective(limited, params)

    def over_limit(result) -> tuple[float, float]:  # (strength term, over-stretched share of the volume)
        state = judge.solve_state(logit(result.beta), result.pressures / judge.pressure_scale, np.eye(3)[None],
                                  np.zeros((1, 3)))
        assert state is not None
        tets, residual, _, _ = judge.strength_rows(state, 0)
        volumes = state.model.rest_volumes
        return float(residual @ residual), float(volumes[tets].sum() / volumes.sum())

    free = optimize_problem(problem, params, quiet=True)
    within = optimize_problem(limited, params, quiet=True)
    free_term, free_share = over_limit(free)
    within_term, within_share = over_limit(within)
    assert free.hausdorff[0] <= 1e-3 and free_term > 0 and free_share > 1e-3
    assert within.strength_term == pytest.approx(within_term, rel=1e-3)
    assert within_term <= 1e-2 * free_term and within_share <= 0.5 * free_share
    assert within.pressures[0, 0] < 0.9 * true_pressure
    # The trade: still far better than the rest shape, but not the unlimited design's match.
    assert free.hausdorff[0] < within.hausdorff[0] < 0.5 * within.log[0]["hausdorff"][0]
