"""Target workers: the targets of one design solved in worker processes give what one process gives."""

import dataclasses
import gc

import numpy as np
import pytest
from cylinder_designs import with_known_targets

from pneu_ros.errors import InputError
from pneu_ros.optimize import OptimizeParams, design_problem, optimize_problem
from pneu_ros.optimize.palette import load_palette
from pneu_ros.optimize.problem import PneumaticObjective, target_process_count
from pneu_ros.optimize.strength import stretch_limit
from pneu_ros.optimize.target_workers import WorkerError, shared_workers

PRESSURES = np.array([[0.3, 0.0], [0.0, 0.3]])  # p / E_soft: each target inflates one chamber


@pytest.fixture(scope="module")
def two_target_problem(small_two_chamber_design):
    design, fixed = small_two_chamber_design
    params = OptimizeParams(max_iterations=40, hausdorff_samples=4000)
    problem = design_problem(design, params, fixed=fixed)
    return with_known_targets(problem, params, np.linspace(-6.0, -2.0, design.n_groups), PRESSURES), params


def _parallel(params: OptimizeParams) -> OptimizeParams:
    return dataclasses.replace(params, target_processes=2, parallel_min_tets=0)


def test_the_process_count_follows_targets_cores_and_mesh_size(monkeypatch) -> None:
    monkeypatch.setattr("pneu_ros.optimize.problem.available_cores", lambda: 2)
    auto = OptimizeParams()
    assert target_process_count(auto, 1, 10**6) == 1          # one target: nothing to share
    assert target_process_count(auto, 4, 10**6) == 2          # up to the cores
    assert target_process_count(auto, 4, auto.parallel_min_tets - 1) == 1  # a small mesh: serial
    assert target_process_count(dataclasses.replace(auto, target_processes=3), 4, 10) == 3
    assert target_process_count(dataclasses.replace(auto, target_processes=3), 2, 10) == 2
    assert target_process_count(dataclasses.replace(auto, target_processes=1), 4, 10**6) == 1
    monkeypatch.setattr("pneu_ros.optimize.problem.available_cores", lambda: 1)
    assert target_process_count(auto, 4, 10**6) == 1
    with pytest.raises(InputError, match="optimize.target_processes"):
        OptimizeParams(target_processes=-1)


def test_workers_give_the_equilibria_linearization_and_trial_of_one_process(two_target_problem) -> None:
    problem, params = two_target_problem
    # With the strength rows too: a safety factor this high leaves tets beyond their limit.
    problem = dataclasses.replace(problem, stretch_limit=stretch_limit(load_palette(), 40.0))
    logits = np.full(problem.materials.n_groups, -1.0)
    out = {}
    for parallel in (False, True):
        objective = PneumaticObjective(problem, _parallel(params) if parallel else params)
        assert objective.n_processes == (2 if parallel else 1)
        state = objective.solve_state(logits, 0.8 * PRESSURES, np.tile(np.eye(3), (2, 1, 1)), np.zeros((2, 3)))
        assert state is not None
        assert all(len(objective.strength_rows(state, j)[0]) for j in range(2))
        linearization, _ = objective.linearize(state)
        h, g = linearization.hessian, linearization.gradient
        step = -np.linalg.solve(h + 1e-3 * np.diag(np.diag(h)) + 1e-12 * np.eye(len(g)), g)
        step = np.clip(step, -0.1, 0.1)
        trial = objective.retract(state, step, linearization)
        assert trial is not None
        out[parallel] = (h, g, [e.x for e in trial.equilibria], objective.objective(trial))
    (h1, g1, x1, f1), (h2, g2, x2, f2) = out[False], out[True]
    assert np.abs(h1 - h2).max() <= 1e-9 * np.abs(h1).max()
    assert np.abs(g1 - g2).max() <= 1e-9 * np.abs(g1).max()
    assert max(float(np.abs(a - b).max()) for a, b in zip(x1, x2, strict=True)) <= 1e-12
    assert f2 == pytest.approx(f1, rel=1e-9)


def test_a_two_target_design_in_workers_matches_the_serial_one_and_leaves_nothing_behind(two_target_problem) -> None:
    problem, params = two_target_problem
    params = dataclasses.replace(params, max_iterations=6)
    serial = optimize_problem(problem, params, quiet=True)
    before = sum(shared_workers(2).broadcast("cpu"))
    parallel = optimize_problem(problem, _parallel(params), quiet=True)
    assert sum(shared_workers(2).broadcast("cpu")) - before > 0.1  # the workers did the solves
    assert parallel.iterations == serial.iterations
    assert np.allclose(parallel.pressures, serial.pressures, rtol=1e-6, atol=0)
    assert np.allclose(parallel.beta, serial.beta, rtol=1e-6, atol=1e-9)
    assert np.allclose(parallel.hausdorff, serial.hausdorff, rtol=1e-6)
    assert max(parallel.hausdorff) < 0.5 * min(parallel.log[0]["hausdorff"])  # it did optimize
    gc.collect()
    # Every state and objective the run made is gone from the workers too.
    assert shared_workers(2).broadcast("count") == [(0, 0), (0, 0)]


def test_the_workers_drop_each_state_the_main_process_drops(two_target_problem) -> None:
    problem, params = two_target_problem
    objective = PneumaticObjective(problem, _parallel(params))
    logits = np.zeros(problem.materials.n_groups)
    states = [objective.solve_state(logits, s * PRESSURES, np.tile(np.eye(3), (2, 1, 1)), np.zeros((2, 3)))
              for s in (0.5, 1.0, 1.5)]
    assert all(state is not None for state in states)
    workers = shared_workers(2)
    assert workers.broadcast("count") == [(3, 1), (3, 1)]
    del states[1]
    gc.collect()
    assert workers.broadcast("count") == [(2, 1), (2, 1)]
    # A trial retracts from the state it was linearized at, not from another one the workers hold.
    base = states[1]
    linearization, _ = objective.linearize(base)
    step = np.zeros(objective.n_unknowns)
    trial = objective.retract(base, step, linearization)
    assert trial is not None
    # A zero step from the right base starts at its equilibrium: no Newton step is needed.
    assert [e.newton_iterations for e in trial.equilibria] == [0, 0]
    with pytest.raises(ValueError, match="not this state's"):
        objective.retract(states[0], step, linearization)
    objective.close()
    assert workers.broadcast("count") == [(0, 0), (0, 0)]


def test_a_failed_or_dead_worker_is_reported_and_replaced(two_target_problem) -> None:
    problem, params = two_target_problem
    objective = PneumaticObjective(problem, _parallel(params))
    state = objective.solve_state(np.zeros(problem.materials.n_groups), PRESSURES, np.tile(np.eye(3), (2, 1, 1)),
                                  np.zeros((2, 3)))
    assert state is not None
    state.key = -1  # a state the workers never saw
    with pytest.raises(WorkerError, match="target worker 0 failed"):
        objective.linearize(state)
    workers = shared_workers(2)
    with pytest.raises(AttributeError):  # a worker's own exception, raised here ...
        workers.broadcast("no such command", objective._uid)
    assert not workers.broken and workers.broadcast("count")  # ... leaves the workers in service
    workers._processes[1].kill()
    workers._processes[1].wait()
    with pytest.raises(WorkerError, match="target worker 1 (died|is gone)"):
        workers.broadcast("count")
    assert workers.broken
    fresh = PneumaticObjective(problem, _parallel(params))  # new workers start on next use
    assert fresh.solve_state(np.zeros(problem.materials.n_groups), PRESSURES, np.tile(np.eye(3), (2, 1, 1)),
                             np.zeros((2, 3))) is not None
    assert shared_workers(2) is not workers
