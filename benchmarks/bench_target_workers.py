"""The optimizer with its targets in worker processes, against all in one process (issue 18.3).

    .venv/bin/python benchmarks/bench_target_workers.py [--edge-mm 1.6] [--iterations 8] [--repeats 3]

A two-target design: the optimizer tests' two-chamber cylinder (tests/cylinder_designs.py),
whose targets are a known design inflated in one chamber each (0.3 E_soft). Levenberg–Marquardt
runs ``--iterations`` iterations from the default start, once with ``optimize.target_processes``
1 and once with 2, alternately ``--repeats`` times (the machine's speed drifts between runs; an
alternation sees the same drift both ways). Prints one markdown row per run: wall time (s), the
CPU of the process and its workers (s), iterations and the final Hausdorff distances, which the
two ways must share.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from cylinder_designs import two_chamber_design, with_known_targets  # noqa: E402

PRESSURES = np.array([[0.3, 0.0], [0.0, 0.3]])  # p / E_soft: each target inflates one chamber


def _problem(edge_mm: float) -> tuple[Any, Any]:
    """The two-chamber cylinder's problem with two targets made by a known design, and its params."""
    from pneu_ros.optimize import OptimizeParams, design_problem

    design, fixed = two_chamber_design(edge=edge_mm * 1e-3)
    params = OptimizeParams(hausdorff_samples=4000, target_processes=1)
    problem = design_problem(design, params, fixed=fixed)
    return with_known_targets(problem, params, np.linspace(-6.0, -2.0, design.n_groups), PRESSURES), params


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--edge-mm", type=float, default=1.6, help="tet edge of the test cylinder, mm (default 1.6)")
    parser.add_argument("--iterations", type=int, default=8, help="Levenberg–Marquardt iterations (default 8)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per way, alternating (default 3)")
    args = parser.parse_args()
    if not 0.5 <= args.edge_mm <= 5.0 or args.iterations < 1 or args.repeats < 1:
        parser.error("--edge-mm must be in [0.5, 5] mm, --iterations and --repeats >= 1")
    from pneu_ros.optimize import optimize_problem

    problem, params = _problem(args.edge_mm)
    params = dataclasses.replace(params, max_iterations=args.iterations, relative_decrease_tolerance=1e-12)
    ways = {"one process": params, "two worker processes": dataclasses.replace(params, target_processes=2)}
    # Start the workers (about a second) before any run is timed.
    optimize_problem(problem, dataclasses.replace(ways["two worker processes"], max_iterations=1), quiet=True)
    print(f"{problem.mesh.n_tets} tets, {problem.materials.n_groups} groups, 2 targets; "
          f"load average {os.getloadavg()[0]:.2f}")
    print("| run | way | wall (s) | CPU (s) | iterations | Hausdorff |")
    print("|---|---|---|---|---|---|")
    best: dict[str, float] = {}
    for repeat in range(args.repeats):
        for name, way in ways.items():
            start = time.perf_counter()
            result = optimize_problem(problem, way, quiet=True)
            wall = time.perf_counter() - start
            best[name] = min(best.get(name, np.inf), wall)
            print(f"| {repeat + 1} | {name} | {wall:.1f} | {result.cpu_seconds:.1f} | {result.iterations} | "
                  f"{', '.join(f'{h:.3e}' for h in result.hausdorff)} |", flush=True)
    print(f"best: one process {best['one process']:.1f} s, two workers {best['two worker processes']:.1f} s, "
          f"{best['one process'] / best['two worker processes']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
