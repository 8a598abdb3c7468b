"""Frame stage benchmark: quad layout figures, Table 1 counts, mesh quality and timings per scene.

Runs the chamber stage (once per scene) and then the frame + design mesh stage, and prints one
row per scene. ``--sweep`` instead varies l_e and r on one scene as in the paper's Fig. 10.

    .venv/bin/python benchmarks/bench_frame.py                 # paper-size scenes
    .venv/bin/python benchmarks/bench_frame.py --coarse        # the tests' coarse scenes
    .venv/bin/python benchmarks/bench_frame.py --sweep cylinder-stretch
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SCENES = ("cylinder-stretch", "cylinder-bend", "cylinder-expand", "twist-expand-cube", "bending-cylinder",
          "gripper", "heart", "breathing")

HEADER = (f"{'scene':18s} {'chamb_s':>7s} {'frame_s':>7s} {'mesh_s':>6s} {'quadE':>5s} {'angle':>6s} {'len%':>5s} "
          f"{'angAll':>6s} {'len%All':>7s} {'#vert':>6s} {'#tet':>6s} {'#bvert':>6s} {'#ch':>3s} {'#var':>5s} "
          f"{'minDih':>6s} {'dih1%':>5s} {'reMax':>6s} {'re99%':>5s} {'w/r':>5s} {'w_sd/r':>6s}")


def _row(label: str, t_layout: float, t_frame: float, t_mesh: float, frame, design) -> str:  # type: ignore[no-untyped-def]
    m, d = frame.metrics, design.metrics
    t, q, w = d["table1"], d["quality"], d["strut_width"]
    r = frame.params.thickness
    return (f"{label:18s} {t_layout:7.1f} {t_frame:7.1f} {t_mesh:6.1f} {m['n_quad_edges']:5d} "
            f"{m['mean_angle_deg']:6.1f} {100 * m['length_share_within_tolerance']:5.1f} "
            f"{m['mean_angle_deg_all_quad_edges']:6.1f} {100 * m['length_share_within_tolerance_all_quad_edges']:7.1f} "
            f"{t['vert']:6d} {t['tet']:6d} {t['bvert']:6d} {t['chamber']:3d} {t['var_mat']:5d} "
            f"{q['min_dihedral_deg']:6.1f} {q['dihedral_p1_deg']:5.1f} {q['radius_edge_ratio_max']:6.1f} "
            f"{q['radius_edge_ratio_p99']:5.2f} {w.get('mean_m', float('nan')) / r:5.2f} "
            f"{w.get('std_m', float('nan')) / r:6.2f}")


def _layout(name: str, coarse: bool):  # type: ignore[no-untyped-def]
    from pneu_ros.design.chambers import ChamberParams, build_chamber_layout
    from pneu_ros.design.scenes import make_scene

    scene = make_scene(name, coarse=coarse)
    start = time.perf_counter()
    # The scene's TetGen volume bound gives Table 1's #tet for the first mesh.
    layout = build_chamber_layout(scene.rest_vertices, scene.faces, scene.targets, target_names=scene.target_names,
                                  params=ChamberParams(max_tet_volume=scene.max_tet_volume or 0.0))
    return layout, time.perf_counter() - start


def _run(layout, params):  # type: ignore[no-untyped-def]
    from pneu_ros.design.design_mesh import build_design_mesh
    from pneu_ros.design.frame import build_frame_from_layout

    start = time.perf_counter()
    frame = build_frame_from_layout(layout, params)
    t_frame = time.perf_counter() - start
    start = time.perf_counter()
    design = build_design_mesh(layout, frame, params)
    return frame, design, t_frame, time.perf_counter() - start


def main() -> int:
    from pneu_ros.design.frame import FrameParams
    from pneu_ros.errors import PneuError

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scenes", nargs="*", default=list(SCENES))
    parser.add_argument("--coarse", action="store_true", help="the coarse scenes of the tests")
    parser.add_argument("--sweep", metavar="SCENE", help="Fig. 10 sweep of l_e and r on SCENE")
    args = parser.parse_args()

    print("angle/len%: frame edges (target <= 15 deg, >= 90 %); angAll/len%All: every quad edge; "
          "w/r: realized strut width over r; times in s")
    print(HEADER)
    if args.sweep:
        layout, t_layout = _layout(args.sweep, args.coarse)
        base = FrameParams()
        variants = [("l_e", dict(edge_length=v * 1e-3)) for v in (4.0, 6.0, 8.0, 10.0)]
        variants += [("r", dict(thickness=v * 1e-3)) for v in (0.5, 1.5, 2.0)]
        for name, change in variants:
            params = dataclasses.replace(base, **change)
            value = next(iter(change.values())) * 1e3
            label = f"{name}={value:g}mm"
            try:
                frame, design, t_frame, t_mesh = _run(layout, params)
            except PneuError as exc:
                print(f"{label:18s} failed: {exc}")
                continue
            print(_row(label, t_layout, t_frame, t_mesh, frame, design), flush=True)
        return 0
    for name in args.scenes:
        try:
            layout, t_layout = _layout(name, args.coarse)
        except Exception as exc:  # report a failing chamber stage and go on with the other scenes
            print(f"{name:18s} chamber stage failed: {type(exc).__name__}: {exc}", flush=True)
            continue
        try:
            frame, design, t_frame, t_mesh = _run(layout, FrameParams())
        except PneuError as exc:
            print(f"{name:18s} failed: {exc}", flush=True)
            continue
        print(_row(name, t_layout, t_frame, t_mesh, frame, design), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
