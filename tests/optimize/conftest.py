"""Fixtures of the optimizer's tests: the small cylinder designs of tests/cylinder_designs.py."""

from __future__ import annotations

import numpy as np
import pytest
from cylinder_designs import sector_design, two_chamber_design

from pneu_ros.design.design_mesh import DesignMesh


@pytest.fixture(scope="session")
def small_design() -> tuple[DesignMesh, np.ndarray]:
    return sector_design()


@pytest.fixture(scope="session")
def small_two_chamber_design() -> tuple[DesignMesh, np.ndarray]:
    return two_chamber_design()


@pytest.fixture(scope="session")
def known_design_bundle(small_design, tmp_path_factory):
    """``(bundle directory, problem, result)``: the target is a known design's own simulation
    (β logits -2, scaled pressure 0.4), optimized from the usual start for 4 iterations."""
    import dataclasses

    from pneu_ros.atomic import atomic_directory
    from pneu_ros.optimize import OptimizeParams, design_problem, optimize_problem, write_design_bundle
    from pneu_ros.optimize.problem import PneumaticObjective

    design, fixed = small_design
    params = OptimizeParams(max_iterations=4)
    problem = design_problem(design, params, fixed=fixed)
    objective = PneumaticObjective(problem, params)
    known = objective.solve_state(np.full(objective.n_groups, -2.0), np.array([[0.4]]), np.eye(3)[None],
                                  np.zeros((1, 3)))
    problem = dataclasses.replace(problem, targets=(known.equilibria[0].x[: problem.n_outer],),
                                  target_names=("inflated",))
    result = optimize_problem(problem, params, quiet=True)
    out = tmp_path_factory.mktemp("bundle") / "design"
    with atomic_directory(out) as staging:
        write_design_bundle(staging, problem, result, params, tet_kind=design.tet_kind, timings={"chambers": 1.0})
    return out, problem, result
