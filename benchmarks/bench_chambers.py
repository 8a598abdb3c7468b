"""Geometry setup I benchmark (paper Sec. 4.1-4.2): chamber construction per scene at the
paper's sizes (Table 1 #vert and #tet of the rest tet mesh, within 25 %).

Run: ``.venv/bin/python benchmarks/bench_chambers.py`` (``--coarse`` for the test meshes,
``--scenes a,b`` for a subset). Prints a Markdown table with the mesh sizes, the chamber
count against the paper's, the wall thickness measured, the wall-clock seconds per stage and
the CPU seconds of the process and its children (all threads; on a shared machine the wall
time can be far above it).
Target: geometry setup (everything here) <= 30 s per scene.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

from pneu_ros.design.chambers import ChamberParams, build_chamber_layout
from pneu_ros.design.scenes import (PAPER_BOUNDARY_VERTICES, PAPER_CHAMBERS, PAPER_TETS, PAPER_VERTICES, SCENE_NAMES,
                                    make_scene)
from pneu_ros.errors import RefusedError
from pneu_ros.fem import backend_name

TARGET_SECONDS = 30.0
STAGES = ("validate", "tetrahedralize", "deform", "rigid", "clusters", "surfaces", "strain_field")


def _cpu_seconds() -> float:
    """CPU seconds of this process (all threads) and its finished children (TetGen checks)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--coarse", action="store_true", help="the coarse test meshes instead of the paper's")
    parser.add_argument("--scenes", default=",".join(SCENE_NAMES), help="comma-separated scene names")
    parser.add_argument("--quality-only", action="store_true",
                        help="no TetGen volume bound (fewer tets than Table 1 for the cube, gripper, bending cylinder)")
    args = parser.parse_args()
    print(f"# Chamber construction ({'coarse' if args.coarse else 'paper sizes'}); "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, sparse solver {backend_name()}\n")
    header = ("| scene | #bvert (paper) | #vert (paper) | #tet (paper) | K | chambers (paper) | min wall mm | "
              + " | ".join(STAGES) + " | total s | CPU s | <= 30 s |")
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    for name in args.scenes.split(","):
        start = time.perf_counter()
        cpu_start = _cpu_seconds()
        scene = make_scene(name, coarse=args.coarse)
        build = time.perf_counter() - start
        timings: dict[str, float] = {}
        start = time.perf_counter()
        try:
            layout = build_chamber_layout(scene.rest_vertices, scene.faces, scene.targets,
                                          params=ChamberParams(max_tet_volume=0.0 if args.quality_only
                                                               else scene.max_tet_volume or 0.0),
                                          target_names=scene.target_names, timings=timings)
            chambers, wall = str(layout.n_chambers), f"{layout.min_wall_thickness * 1e3:.2f}"
            n_vert, n_tet = layout.tet_mesh.n_vertices, layout.tet_mesh.n_tets
        except RefusedError as exc:
            chambers, wall, n_vert, n_tet = "refused", "-", "-", "-"
            print(f"<!-- {name}: {exc} -->")
        total = time.perf_counter() - start + build
        cpu = _cpu_seconds() - cpu_start
        expected = PAPER_CHAMBERS[name] or "refused"
        cells = [f"{timings[s]:.2f}" if s in timings else "-" for s in STAGES]
        print(f"| {name} | {len(scene.rest_vertices)} ({PAPER_BOUNDARY_VERTICES[name]}) | "
              f"{n_vert} ({PAPER_VERTICES[name]}) | "
              f"{n_tet} ({PAPER_TETS[name]}) | {len(scene.targets)} | {chambers} ({expected}) | {wall} | "
              + " | ".join(cells) + f" | {total:.1f} | {cpu:.1f} | {'yes' if total <= TARGET_SECONDS else 'NO'} |",
              flush=True)


if __name__ == "__main__":
    main()
