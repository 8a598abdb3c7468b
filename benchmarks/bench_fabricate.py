"""Fabrication benchmark: time and quality of `pneu fabricate` per step, by mesh size.

Cases: the synthetic test cylinder (one spherical chamber, twelve frame-like groups, a rigid
cap) at two resolutions; the two-chamber test cylinder (no simulation); any ``pneu design``
directory given with ``--bundle DIR`` (through ``fabricate_bundle``, files written to a
temporary directory, so its total includes writing them); and any
design mesh directory (``DesignMesh.save``) given with ``--design-mesh DIR``, whose frame
groups get seeded random moduli between 0.5 and 50 MPa (no optimizer needed, no simulation).

Run: ``.venv/bin/python benchmarks/bench_fabricate.py [--quick] [--bundle DIR] [--design-mesh DIR]``.
Prints a Markdown table. Targets (issue 7): every part watertight and free of
self-intersections, material volume within 1% of the object minus chambers minus channels,
every channel connected, the quantized design's Hausdorff finite.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "fabricate"))

from fabricate_synthetic import PRESSURE, synthetic_parts, two_chamber_design  # noqa: E402

from pneu_ros.fabricate import FabricateParams, FabricationInput, fabricate, fem_shape_solver  # noqa: E402


def synthetic(max_edge: float) -> FabricationInput:
    mesh, youngs, kind, group, outer, chamber, n_outer = synthetic_parts(0, max_edge)
    probe = FabricationInput(mesh=mesh, youngs_modulus=youngs, tet_kind=kind, tet_group=group, chamber_faces=(chamber,),
                             outer_faces=outer, pressures=(np.array([PRESSURE]),), targets=(mesh.vertices[:n_outer],))
    target = fem_shape_solver(probe)(youngs)[0][:n_outer]
    return FabricationInput(mesh=mesh, youngs_modulus=youngs, tet_kind=kind, tet_group=group, chamber_faces=(chamber,),
                            outer_faces=outer, pressures=probe.pressures, targets=(target,),
                            name=f"synthetic {max_edge * 1e3:g} mm")


def from_design_mesh(directory: str) -> FabricationInput:
    from pneu_ros.design.design_mesh import DesignMesh

    dm = DesignMesh.load(directory)
    beta = np.random.default_rng(0).uniform(0.0, 1.0, dm.n_groups)
    youngs = np.where(dm.tet_kind == 1, 50e6, 0.5e6).astype(np.float64)
    frame = dm.tet_kind == 2
    youngs[frame] = ((1 - beta) * 0.5e6 + beta * 50e6)[dm.tet_group[frame]]
    return FabricationInput(mesh=dm.mesh, youngs_modulus=youngs, tet_kind=dm.tet_kind, tet_group=dm.tet_group,
                            chamber_faces=dm.chamber_faces, outer_faces=dm.outer_faces, name=Path(directory).name)


def _h(values) -> str:  # type: ignore[no-untyped-def]
    return "–" if values is None else ", ".join(f"{h:.2e}" for h in values)


def row(design: FabricationInput, result, seconds: float) -> str:  # type: ignore[no-untyped-def]
    checks = result.checks
    t = result.timings
    removed = ", ".join(f"{c.removed_volume * 1e9:.0f}" for c in result.channels)
    tube = ", ".join(f"{np.pi * c.radius ** 2 * c.length * 1e9:.0f}" for c in result.channels)
    return (f"| {design.name} | {design.mesh.n_tets} | {len(design.chamber_faces)} | {len(result.parts)} | "
            f"{result.reassigned_tets} ({100 * result.reassigned_tets / design.mesh.n_tets:.2f}%) | "
            f"{'yes' if checks['watertight']['pass'] else 'NO'} | "
            f"{'yes' if checks['no_self_intersection']['pass'] else 'NO'} | "
            f"{checks['material_overlap']['overlap_m3'] * 1e9:.3f} "
            f"({checks['material_overlap']['mean_depth_m'] * 1e9:.1f}) | "
            f"{checks['volume']['relative_error']:.1e} | {'yes' if checks['channels_connect']['pass'] else 'NO'} | "
            f"{removed} ({tube}) | {result.min_wall * 1e3:.2f} | {len(result.pieces)} | "
            f"{_h(result.hausdorff_continuous)} | {_h(result.hausdorff_quantized)} | {_h(result.hausdorff_printed)} | "
            f"{t['channels']:.2f} | {t['print_surfaces']:.2f} | {t['checks']:.2f} | {t['split']:.2f} | "
            f"{t.get('simulate', 0.0):.2f} | {seconds:.1f} |")


def main() -> None:
    import tempfile

    from pneu_ros.fabricate import fabricate_bundle
    from pneu_ros.fabricate.bundle import load_fabrication_input

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the coarse synthetic cases")
    parser.add_argument("--bundle", action="append", default=[], help="a pneu design directory")
    parser.add_argument("--design-mesh", action="append", default=[], help="a DesignMesh.save directory")
    args = parser.parse_args()
    print("| case | tets | chambers | parts | tets moved by repair | watertight | no self-int. | "
          "overlap mm³ (mean depth nm) | volume error | "
          "channels open | channel volume mm³ (π r² L) | min wall (mm) | pieces | Hausdorff continuous | "
          "Hausdorff quantized | Hausdorff printed | channels s | surfaces s | checks s | split s | simulate s | "
          "total s |")
    print("|" + "---|" * 22)
    edges = (3.0e-3,) if args.quick else (3.0e-3, 1.5e-3)
    for edge in edges:
        design = synthetic(edge)
        start = time.perf_counter()
        result = fabricate(design)
        print(row(design, result, time.perf_counter() - start), flush=True)
    design = two_chamber_design()
    start = time.perf_counter()
    result = fabricate(design, FabricateParams(simulate=False))
    print(row(design, result, time.perf_counter() - start), flush=True)
    for directory in args.design_mesh:
        design = from_design_mesh(directory)
        start = time.perf_counter()
        result = fabricate(design, FabricateParams(simulate=False))
        print(row(design, result, time.perf_counter() - start), flush=True)
    for directory in args.bundle:
        design, _ = load_fabrication_input(directory)
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            result = fabricate_bundle(directory, Path(out) / "fabrication")
            seconds = time.perf_counter() - start
        design = dataclasses.replace(design, name=f"`pneu design` bundle {Path(directory).name}")
        print(row(design, result, seconds), flush=True)


if __name__ == "__main__":
    main()
