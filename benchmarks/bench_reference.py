"""How far a design's own simulation is from a converged one: each target re-simulated with P2 tets.

Usage: ``.venv/bin/python benchmarks/bench_reference.py DESIGN_DIR [DESIGN_DIR ...]``

A design is optimized with the bundle's element (``fem.element``, the nodal-pressure tet by
default) on the design mesh. This script simulates the same design at the same pressures with
that element and with the quadratic mean-dilatation tet (:mod:`pneu_ros.fem.quadratic`), which
converges a full order faster, and prints per target: the Hausdorff distance to the target of
each (relative to the target's bounding-box diagonal), the largest distance between the two
predicted surfaces (mm), and the times. The P2 figure is the nearer estimate of what the
printed object does.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from pneu_ros.fem import FemParams
from pneu_ros.optimize.bundle import _bundle_solver, load_design_bundle, solve_bundle_shapes
from pneu_ros.optimize.metrics import bbox_diagonal, hausdorff_distance

REFERENCE = "quadratic_mean_dilatation"
SAMPLES = 20_000
# P2 does not converge from the design element's equilibrium lifted to its nodes (the pressure
# load sits on the edge nodes, not the corners), so it is reached in load steps from rest.
LOAD_STEPS = 8


def reference_solve(bundle, pressures: np.ndarray) -> tuple[np.ndarray, bool, int]:  # type: ignore[no-untyped-def]
    """P2 outer-vertex positions at ``pressures``, by load steps from rest: (x, converged, Newton steps)."""
    solver = _bundle_solver(bundle, REFERENCE)
    nodes, steps = None, 0
    for k in range(1, LOAD_STEPS + 1):
        result = solver.solve(pressures * k / LOAD_STEPS, nodes, FemParams(max_newton_iterations=40))
        steps += result.newton_iterations
        if not result.converged:
            return result.x[: bundle.n_outer], False, steps
        nodes = result.nodes
    return result.x[: bundle.n_outer], True, steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("designs", nargs="+", metavar="DESIGN_DIR")
    args = parser.parse_args()
    print(f"Load average at start {os.getloadavg()[0]:.1f}\n")
    print("| design | #tet | element | target | Hausdorff, design element | Hausdorff, P2 | "
          "max |x_design - x_P2| (mm) | time design / P2 (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for directory in args.designs:
        bundle = load_design_bundle(directory)
        faces = bundle.outer_faces
        for name, pressures, target in zip(bundle.target_names, bundle.pressures, bundle.targets, strict=True):
            start = time.perf_counter()
            ours, _, ok_ours = solve_bundle_shapes(bundle, pressures)
            middle = time.perf_counter()
            reference, ok_reference, newton_steps = reference_solve(bundle, np.asarray(pressures))
            end = time.perf_counter()
            diagonal = bbox_diagonal(target)
            distances = [hausdorff_distance(x, faces, target, faces, n_samples=SAMPLES, seed=0, relative_to=diagonal)
                         for x in (ours, reference)]
            gap = float(np.linalg.norm(ours - reference, axis=1).max()) * 1e3
            flags = "" if ok_ours and ok_reference else " (not converged)"
            print(f"| {bundle.path.name} | {bundle.mesh.n_tets} | {bundle.element} | {name} | {distances[0]:.2e} "
                  f"| {distances[1]:.2e}{flags} | {gap:.2f} | {middle - start:.1f} / {end - middle:.1f} "
                  f"({newton_steps} Newton steps in {LOAD_STEPS} load steps) |", flush=True)
    print(f"\nLoad average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
