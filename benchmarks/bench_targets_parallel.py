"""Can the targets of one design be solved side by side? Serial, threads and processes (issue 18.3).

    .venv/bin/python benchmarks/bench_targets_parallel.py [--edge-mm 1.6] [--repeats 2]

Given the materials, each target's equilibrium is independent of the others'. This times the
equilibria of a two-target design (the optimizer tests' two-chamber cylinder, each target
inflating one chamber by 60 kPa, from rest) three ways: one after the other in this process;
in two threads, each with its own solver; and in two spawned processes, each building its own
solver (the build is not timed). Run it as is and with ``OPENBLAS_NUM_THREADS=1``: the sparse
Cholesky's BLAS is itself threaded. Prints one markdown table row per way: wall time of the two
equilibria (s, best of ``--repeats``) and the process's CPU time over it.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import multiprocessing
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from cylinder_designs import two_chamber_design  # noqa: E402

PRESSURE = 60e3  # Pa gauge, in one chamber per target


def _design(edge_mm: float) -> Any:
    """The two-chamber cylinder of tests/cylinder_designs.py and its objective."""
    from pneu_ros.optimize.optimizer import design_problem
    from pneu_ros.optimize.problem import PneumaticObjective

    design, _fixed = two_chamber_design(edge=edge_mm * 1e-3)
    return PneumaticObjective(design_problem(design))


def _solver(objective: Any) -> Any:
    from pneu_ros.fem.equilibrium import EquilibriumSolver

    problem = objective.problem
    return EquilibriumSolver(objective.model, problem.chamber_faces,
                             None if objective.floating else problem.fixed, None)


def _pressures(j: int) -> np.ndarray:
    pressures = np.zeros(2)
    pressures[j] = PRESSURE
    return pressures


def _solve(objective: Any, solver: Any, j: int) -> int:
    result = solver.solve(_pressures(j), None, objective.fem_params, model=objective.model)
    if not result.converged:
        raise RuntimeError(f"target {j}: no equilibrium")
    return int(result.newton_iterations)


_worker: dict[str, Any] = {}


def _worker_init(edge_mm: float) -> None:
    objective = _design(edge_mm)
    _worker.update(objective=objective, solver=_solver(objective))


def _worker_solve(j: int) -> float:
    start = time.perf_counter()
    _solve(_worker["objective"], _worker["solver"], j)
    return time.perf_counter() - start


def _timed(run: Any, repeats: int) -> tuple[float, float]:
    best_wall, cpu_ratio = np.inf, 0.0
    for _ in range(repeats):
        wall0, cpu0 = time.perf_counter(), time.process_time()
        run()
        wall = time.perf_counter() - wall0
        if wall < best_wall:
            best_wall, cpu_ratio = wall, (time.process_time() - cpu0) / wall
    return best_wall, cpu_ratio


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--edge-mm", type=float, default=1.6, help="tet edge of the test cylinder, mm (default 1.6)")
    parser.add_argument("--repeats", type=int, default=2, help="runs per way; the best is kept (default 2)")
    args = parser.parse_args()
    if not 0.5 <= args.edge_mm <= 5.0 or args.repeats < 1:
        parser.error("--edge-mm must be in [0.5, 5] mm and --repeats >= 1")
    objective = _design(args.edge_mm)
    solvers = [_solver(objective), _solver(objective)]
    _solve(objective, solvers[0], 0)  # warm-up: imports, symbolic analysis
    blas = os.environ.get("OPENBLAS_NUM_THREADS", "unset")
    print(f"{len(objective.model.mesh.tets)} tets; OPENBLAS_NUM_THREADS={blas}; load average {os.getloadavg()[0]:.2f}")
    print("| way | two equilibria, wall (s) | CPU / wall |")
    print("|---|---|---|")

    def serial() -> None:
        for j in range(2):
            _solve(objective, solvers[j], j)

    def threads() -> None:
        workers = [threading.Thread(target=_solve, args=(objective, solvers[j], j)) for j in range(2)]
        for worker in workers:
            worker.start()
        for worker in workers:
            worker.join()

    for name, run in (("one after the other", serial), ("two threads", threads)):
        wall, ratio = _timed(run, args.repeats)
        print(f"| {name} | {wall:.2f} | {ratio:.2f} |", flush=True)
    # Spawned, not forked: a fork after OpenBLAS has started its threads can hang the child.
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=context, initializer=_worker_init,
                                                initargs=(args.edge_mm,)) as pool:
        list(pool.map(_worker_solve, [0, 1]))  # builds and warms up both workers
        best = np.inf
        for _ in range(args.repeats):
            start = time.perf_counter()
            list(pool.map(_worker_solve, [0, 1]))
            best = min(best, time.perf_counter() - start)
    print(f"| two processes | {best:.2f} | – |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
