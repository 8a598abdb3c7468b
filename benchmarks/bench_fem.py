"""FEM core benchmark: one inflation solve on a 12.6k-tet and a 63k-tet cylinder with one
chamber, per element and ν, ours against scikit-fem's hyperelasticity on the same mesh, energy
and pressure (the linear element, which is the energy the peer writes), plus energy/gradient/
Hessian assembly throughput on one core, and the accuracy of each element against a radial
1-D solve of a thick sphere (issue 16's case: R 20 mm, 10 mm cavity, E 0.6 MPa, 20 kPa).

Run: ``.venv/bin/python benchmarks/bench_fem.py`` (``--quick`` skips the peer on the large
mesh). Prints a Markdown table; targets: 12.6k tets in <= 2 s and >= 5x faster than the
peer; assembly >= 300k tets/s on one core.

The peer is written with scikit-fem's form language: the same Neo-Hookean energy (paper
λ), the chamber pressure as a follower load ``p cof(F) N`` on the chamber facets with its
exact linearization, full Newton steps (halved only if a tet would invert), its default
sparse solver (``skfem.solve``, SuperLU), and the same convergence test.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import time

import numpy as np

from pneu_ros.fem import ElasticModel, EquilibriumSolver, FemParams, backend_name, elastic_model, lame_parameters
from pneu_ros.mesh import TetMesh, cylinder_surface, tetrahedralize

YOUNGS = 5.0e5  # Pa
POISSON = 0.45
PRESSURE = 5.0e4  # Pa gauge
# (element, ν) per row: the paper's tet at the old design ν, then both at the palette's ν.
ELEMENTS = ("linear", "nodal_pressure", "nodal_pressure_star", "quadratic_mean_dilatation")
VARIANTS = (("linear", 0.45), ("linear", 0.49), ("nodal_pressure", 0.49), ("nodal_pressure_star", 0.49),
            ("quadratic", 0.49), ("quadratic_mean_dilatation", 0.49))
# Elements the scikit-fem peer writes too: the same energy with its P1 or P2 basis.
PEER_ELEMENTS = {"linear": "P1", "quadratic": "P2"}
TOLERANCE = 1e-8

# (label, surface edge length m, max tet volume m^3): about the paper's cylinders.
MESHES = (("12.6k", 0.002, None), ("63k", 0.0013, 3.05e-10))


def build_mesh(edge: float, max_volume: float | None) -> tuple[TetMesh, np.ndarray, np.ndarray]:
    outer_v, outer_f = cylinder_surface(0.010, 0.050, edge)
    inner_v, inner_f = cylinder_surface(0.006, 0.034, edge)
    mesh = tetrahedralize(outer_v, outer_f, holes=[(inner_v, inner_f)], max_volume=max_volume)
    chamber = inner_f + len(outer_v)
    fixed = mesh.vertices[:, 2] <= mesh.vertices[:, 2].min() + 1e-9  # bottom cap
    return mesh, chamber, fixed


def solve_ours(mesh: TetMesh, chamber: np.ndarray, fixed: np.ndarray, repeats: int = 3,  # type: ignore[no-untyped-def]
               element: str = "linear", poisson: float = POISSON):
    """Best of ``repeats`` cold solves (model, pattern, analysis and Newton from rest each time):
    the machine is shared, and the minimum is the least disturbed run."""
    best = None
    for _ in range(repeats):
        start = time.perf_counter()
        model = elastic_model(mesh, YOUNGS, poisson, element=element)
        solver = EquilibriumSolver(model, [chamber], fixed)
        setup = time.perf_counter() - start
        result = solver.solve([PRESSURE], params=FemParams(newton_tolerance=TOLERANCE))
        total = time.perf_counter() - start
        if best is None or total < best[2]:
            best = (result, setup, total)
    return best


def solve_scikit_fem(mesh: TetMesh, chamber: np.ndarray, fixed: np.ndarray,  # type: ignore[no-untyped-def]
                     poisson: float = POISSON, basis_order: str = "P1"):
    """Newton with scikit-fem assembly and its default solver; returns (x, iterations, seconds).

    ``basis_order`` "P2" uses its quadratic tets with the full 4-point rule (the energy of our
    ``quadratic`` element; our default quadratic one integrates the volumetric part once per
    tet, so the two differ by their discretization only)."""
    from skfem import (Basis, BilinearForm, ElementTetP1, ElementTetP2, ElementVector, FacetBasis, LinearForm,
                       MeshTet, condense, solve)
    from skfem.helpers import ddot, det, grad, inv, mul, transpose

    start = time.perf_counter()
    mu, lam = (float(v) for v in lame_parameters(YOUNGS, poisson, "paper"))
    skmesh = MeshTet(mesh.vertices.T.copy(), mesh.tets.T.copy())
    quadratic = basis_order == "P2"
    element = ElementVector(ElementTetP2() if quadratic else ElementTetP1())
    basis = Basis(skmesh, element, intorder=2 if quadratic else 1)
    facet_index = {tuple(f): k for k, f in enumerate(np.sort(skmesh.facets.T, axis=1).tolist())}
    chamber_facets = np.array([facet_index[tuple(sorted(f))] for f in chamber.tolist()])
    facet_basis = FacetBasis(skmesh, element, facets=chamber_facets, intorder=4 if quadratic else 2)
    identity = np.eye(3)[:, :, None, None]

    def kinematics(w):  # type: ignore[no-untyped-def]
        f = identity + grad(w["prev"])
        j = det(f)
        h = transpose(inv(f))
        return f, j, h

    @BilinearForm
    def stiffness(u, v, w):  # type: ignore[no-untyped-def]
        f, j, h = kinematics(w)
        g = grad(u)
        d_stress = (mu * g + (mu - lam * np.log(j)) * mul(h, mul(transpose(g), h)) + lam * ddot(h, g) * h)
        return ddot(d_stress, grad(v))

    @LinearForm
    def internal(v, w):  # type: ignore[no-untyped-def]
        f, j, h = kinematics(w)
        stress = mu * (f - h) + lam * np.log(j) * h
        return ddot(stress, grad(v))

    @LinearForm
    def pressure_load(v, w):  # type: ignore[no-untyped-def]
        f, j, h = kinematics(w)
        cof_n = np.einsum("ij...,j...->i...", j * h, w.n)
        return PRESSURE * np.einsum("i...,i...->...", v, cof_n)

    @BilinearForm
    def pressure_stiffness(u, v, w):  # type: ignore[no-untyped-def]
        f, j, h = kinematics(w)
        g = grad(u)
        d_cof = j * (ddot(h, g) * h - mul(h, mul(transpose(g), h)))
        return PRESSURE * np.einsum("i...,i...->...", v, np.einsum("ij...,j...->i...", d_cof, w.n))

    nodal = basis.nodal_dofs  # (3, n_vertices)
    fixed_dofs = nodal[:, fixed].ravel()
    if quadratic:  # the edge dofs of edges with both ends held
        fixed_edges = np.all(fixed[skmesh.edges], axis=0)
        fixed_dofs = np.concatenate([fixed_dofs, basis.edge_dofs[:, fixed_edges].ravel()])
    free = np.setdiff1d(np.arange(basis.N), fixed_dofs)
    u = np.zeros(basis.N)
    reference = None
    iterations = 0
    for iterations in range(1, 60):
        prev = basis.interpolate(u)
        prev_facet = facet_basis.interpolate(u)
        residual = internal.assemble(basis, prev=prev) + pressure_load.assemble(facet_basis, prev=prev_facet)
        if reference is None:
            reference = np.linalg.norm(pressure_load.assemble(facet_basis, prev=prev_facet))
        if np.linalg.norm(residual[free]) / reference < TOLERANCE:
            iterations -= 1
            break
        matrix = stiffness.assemble(basis, prev=prev) + pressure_stiffness.assemble(facet_basis, prev=prev_facet)
        du = solve(*condense(matrix, -residual, D=fixed_dofs))
        step = 1.0
        while True:
            trial = u + step * du
            f = np.eye(3)[:, :, None, None] + grad(basis.interpolate(trial))
            if np.all(det(f) > 0):
                break
            step *= 0.5
        u = trial
    x = mesh.vertices + u[nodal].T
    return x, iterations, time.perf_counter() - start


def assembly_throughput(mesh: TetMesh, repeats: int = 9, element: str = "linear",
                        poisson: float = POISSON) -> tuple[float, float]:
    """Energy + gradient + full CSR Hessian per second, in tets/s, pinned to one core.

    Returns ``(by CPU time, by wall time)``, each the best of ``repeats``: on a shared
    machine the wall clock also counts other processes' turns on that core.
    """
    model = ElasticModel(mesh, YOUNGS, poisson, element=element)
    x = mesh.vertices * 1.01 + 1e-4 * np.sin(mesh.vertices * 400.0)
    model.energy_gradient_hessian(x)  # builds the pattern once
    affinity = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(affinity)})
    try:
        best_cpu = best_wall = np.inf
        for _ in range(repeats):
            wall, cpu = time.perf_counter(), time.process_time()
            model.energy_gradient_hessian(x)
            best_cpu = min(best_cpu, time.process_time() - cpu)
            best_wall = min(best_wall, time.perf_counter() - wall)
    finally:
        os.sched_setaffinity(0, affinity)
    return mesh.n_tets / best_cpu, mesh.n_tets / best_wall


def machine() -> str:
    try:
        model = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
    except (OSError, StopIteration):
        model = platform.processor()
    blas = "openblas-pthread" if "openblas" in subprocess.run(
        ["bash", "-c", "readlink -f /etc/alternatives/libblas.so.3-x86_64-linux-gnu"],
        capture_output=True, text=True).stdout else "reference BLAS"
    return (f"{os.cpu_count()} cores, {model}, Python {platform.python_version()}, "
            f"sparse solver {backend_name()} ({blas})")


def sphere_accuracy(subdivisions: int = 4, max_volume: float | None = 3.5e-8,
                    elements: tuple[str, ...] = ELEMENTS[:3]) -> None:
    """Relative error of the cavity's volume change against the radial 1-D reference, per element and ν."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "fem"))
    from radial_sphere import inflate_sphere

    from pneu_ros.fem import chamber_volume, solve_equilibrium
    from pneu_ros.mesh import sphere_surface

    inner, outer, youngs, pressure = 10e-3, 20e-3, 0.6e6, 20e3
    outer_v, outer_f = sphere_surface(outer, subdivisions)
    inner_v, inner_f = sphere_surface(inner, subdivisions)
    mesh = tetrahedralize(outer_v, outer_f, holes=[(inner_v, inner_f)], max_volume=max_volume)
    chamber = inner_f + len(outer_v)
    rest = chamber_volume(mesh.vertices, chamber)
    print(f"\nThick sphere (R {outer * 1e3:g} mm, cavity {inner * 1e3:g} mm, E {youngs:g} Pa, {pressure:g} Pa gauge), "
          f"{mesh.n_tets} tets, {mesh.n_vertices} vertices: error of the cavity's relative volume change "
          "against the radial 1-D solve (solve time in s)\n")
    print("| ν | " + " | ".join(elements) + " |")
    print("|---|" + "---|" * len(elements))
    for nu in (0.3, 0.45, 0.49):
        mu, lam = lame_parameters(youngs, nu, "paper")
        radius = inflate_sphere(inner, outer, pressure, float(mu), float(lam))
        reference = (radius**3 - inner**3) / inner**3
        cells = []
        for element in elements:
            start = time.perf_counter()
            result = solve_equilibrium(elastic_model(mesh, youngs, nu, element=element), [chamber], [pressure])
            change = (result.chamber_volumes[0] - rest) / rest
            cells.append(f"{100 * (change - reference) / reference:+.2f} % ({time.perf_counter() - start:.1f})")
        print(f"| {nu} | {' | '.join(cells)} |", flush=True)


def sphere_tables() -> None:
    """The sphere at 30k tets with the one-F elements, then on coarser meshes with the P2 ones,
    where a P2 solve costs about what the others cost at 30k tets."""
    sphere_accuracy()
    for subdivisions in (2, 3):
        sphere_accuracy(subdivisions, None, ("nodal_pressure", "quadratic", "quadratic_mean_dilatation"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="skip the scikit-fem peer on the 63k mesh")
    parser.add_argument("--sphere-only", action="store_true", help="only the thick-sphere accuracy tables")
    args = parser.parse_args()
    print(f"Machine: {machine()}; load average at start {os.getloadavg()[0]:.1f}")
    if args.sphere_only:
        sphere_tables()
        return
    print(f"Material E = {YOUNGS:g} Pa, paper lambda; chamber pressure {PRESSURE:g} Pa; "
          f"bottom cap fixed; tolerance {TOLERANCE:g} (relative force residual). Ours: best of 3 cold "
          "solves; peer (linear element only, the same energy): one; assembly: energy + gradient + "
          "full CSR Hessian, best of 9, pinned to one core.\n")
    print("| mesh | tets | vertices | element | ν | ours: setup + solve (s) | Newton its | scikit-fem (s) | its "
          "| speed-up | max |x_ours - x_peer| / max |u| | assembly, 1 core, CPU / wall (tets/s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for label, edge, max_volume in MESHES:
        mesh, chamber, fixed = build_mesh(edge, max_volume)
        for element, poisson in VARIANTS:
            quadratic = element.startswith("quadratic")
            if quadratic and label != MESHES[0][0]:
                continue  # P2 on the 63k mesh is about 300k nodes: a reference, not a row to time
            result, setup, ours = solve_ours(mesh, chamber, fixed, repeats=1 if quadratic else 3,
                                             element=element, poisson=poisson)
            throughput = (assembly_throughput(mesh, element=element, poisson=poisson)
                          if element in ELEMENTS[:3] else (np.nan, np.nan))
            if element not in PEER_ELEMENTS or (args.quick and label != MESHES[0][0]):
                peer_cells = "not run | | | "
            else:
                x_peer, peer_iterations, peer = solve_scikit_fem(mesh, chamber, fixed, poisson, PEER_ELEMENTS[element])
                displacement = np.linalg.norm(result.x - mesh.vertices, axis=1).max()
                difference = np.linalg.norm(result.x - x_peer, axis=1).max() / displacement
                peer_cells = f"{peer:.2f} | {peer_iterations} | {peer / ours:.1f}x | {difference:.1e}"
            print(f"| {label} | {mesh.n_tets} | {mesh.n_vertices} | {element} | {poisson} "
                  f"| {setup:.2f} + {ours - setup:.2f} = {ours:.2f} "
                  f"| {result.newton_iterations}{'' if result.converged else ' (not converged)'} | {peer_cells} "
                  f"| {throughput[0]:,.0f} / {throughput[1]:,.0f} |")
    sphere_tables()
    print(f"\nLoad average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
