"""``pneu bench``: Table 1 of the paper, row by row, beside the paper's own numbers."""

from __future__ import annotations

import argparse
from typing import Any

# Table 1 of the paper: (scene, mode) -> n_vert, n_tet, n_bvert, n_target, n_chamber, n_var_mat,
# n_iteration, seconds, Hausdorff per target.
PAPER_TABLE1: dict[str, dict[str, Any]] = {
    "cylinder-stretch": dict(scene="cylinder-stretch", mode="frame",
                             row=(4173, 12602, 4400, 1, 1, 661, 86, 522, [4.18e-3])),
    "cylinder-bend": dict(scene="cylinder-bend", mode="frame", row=(4173, 12602, 4400, 1, 1, 661, 100, 508, [4.62e-3])),
    "cylinder-expand": dict(scene="cylinder-expand", mode="frame",
                            row=(4173, 12602, 4400, 1, 1, 661, 20, 218, [2.92e-2])),
    "cylinder-stretch-II": dict(scene="cylinder-stretch", mode="full-space",
                                row=(4173, 12602, 4400, 1, 1, 1862, 54, 1737, [2.22e-2])),
    "cylinder-bend-II": dict(scene="cylinder-bend", mode="full-space",
                             row=(4173, 12602, 4400, 1, 1, 1862, 53, 1839, [1.21e-2])),
    "cylinder-expand-II": dict(scene="cylinder-expand", mode="full-space",
                               row=(4173, 12602, 4400, 1, 1, 1862, 27, 1429, [2.44e-2])),
    "breathing": dict(scene="breathing", mode="frame", row=(5602, 20270, 7222, 1, 1, 46, 12, 26, [1.44e-2])),
    "gripper": dict(scene="gripper", mode="frame", row=(8426, 41449, 4400, 1, 1, 235, 36, 204, [2.24e-2])),
    "twist-expand-cube": dict(scene="twist-expand-cube", mode="frame",
                              row=(13369, 67783, 5074, 1, 1, 606, 45, 1744, [3.00e-2])),
    "heart": dict(scene="heart", mode="frame", row=(13477, 57859, 9950, 2, 2, 777, 36, 2011, [6.27e-3, 1.03e-2])),
    "bending-cylinder": dict(scene="bending-cylinder", mode="frame",
                             row=(14130, 62847, 6104, 4, 4, 765, 59, 12657, [1.95e-2, 1.99e-2, 1.99e-2, 1.98e-2])),
}
# Problem sizes for `--size paper` (the default): per scene, the scene resolution (coarse or
# full), the TetGen volume bound ("scene": the scene's own bound, None: quality only) and
# configuration overrides whose design mesh is nearest the paper's #tet and #var-mat, measured
# 2026-12-16 (benchmarks/README.md, "Optimization and Table 1").
# Cylinders: the coarse scene, 4772 verts / 23860 tets (paper 12602, +89 %): the paper's #tet
# needs coarser frame-layer triangles (3 mm: 12727 tets) than frame.chamber_layer makes
# (min(2 gap, 2 r) = 2 mm), and neither a volume bound, TetGen's quality ratio nor
# frame.surface_edge_length gets there (the layer and its gap to the chamber hold 13.9k tets).
# Their frame at the paper's l_e = 6 mm has 237-273 groups against the paper's 661; l_e = 4 mm
# gives 546-575 (-13 to -17 %). Gripper: the full scene with quality only, 9279 / 41387 (paper
# 8426 / 41449, -0.1 %; the scene's own bound gives 47667), 213 groups (paper 235) at 6 mm.
# Heart (2026-12-24): the full scene has 84612 tets with or without its bound (paper 57859,
# +46 %; the design mesh is bounded by surfaces); its frame has 188 groups at 6 mm against the
# paper's 777, and 653 (-16 %) at 3 mm. The heart's accuracy follows the frame's density
# (benchmarks/README.md, "The heart's frame density").
# Scenes not measured keep the full scene and its bound.
_CYLINDER_SIZE = (True, None, ("frame.edge_length=4e-3",))
PAPER_SIZE: dict[str, tuple[bool, str | None, tuple[str, ...]]] = {
    "cylinder-stretch": _CYLINDER_SIZE, "cylinder-bend": _CYLINDER_SIZE, "cylinder-expand": _CYLINDER_SIZE,
    "gripper": (False, None, ()),
    "heart": (False, "scene", ("frame.edge_length=3e-3",)),
}
SIZES = ("paper", "coarse", "full")
COLUMNS = ("n_vert", "n_tet", "n_bvert", "n_target", "n_chamber", "n_var_mat", "n_iteration", "seconds", "hausdorff")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "bench", help="run Table 1's scenes through `pneu design` and print them beside the paper's numbers",
        description=("Rows: " + ", ".join(PAPER_TABLE1) + ". The -II rows are the full-space baseline of "
                     "Sec. 8. Time is the optimization's wall time (s), the palette stage included; Hausdorff is "
                     "the printed design's (on the palette), relative to the target's bounding-box diagonal, "
                     "and the continuous optimum's follows it. Pressures are unbounded and strength is "
                     "reported, not limited, as in the paper (optimize.max_pressure=0 and "
                     "optimize.strength_limit=false before your --set; --set optimize.max_pressure=supply and "
                     "optimize.strength_limit=true design for the rig's supply and the materials' strength as "
                     "`pneu design` does)."))
    p.add_argument("rows", metavar="SCENE", nargs="*", help="Table 1 rows to run (default: all)")
    p.add_argument("-o", "--output", metavar="DIR",
                   help="keep each row's design directory in DIR/<row> (and resume finished stages)")
    p.add_argument("--size", choices=SIZES, default="paper",
                   help=("problem size: 'paper' (default) the settings nearest the paper's #tet and #var-mat "
                         "per scene (see PAPER_SIZE in pneu_ros/cli/bench.py), 'coarse' the coarse scenes "
                         "(about 1/5 of the boundary vertices, quality meshing), 'full' the full scenes with "
                         "their TetGen bound"))
    p.add_argument("--coarse", action="store_const", dest="size", const="coarse", help="the same as --size coarse")
    p.add_argument("--config", metavar="FILE", help="design configuration YAML")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a configuration value (SI units)")
    p.add_argument("--json", action="store_true", help="print one JSON object per row instead of the table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json
    import os
    import sys
    import tempfile
    from pathlib import Path

    from ..atomic import check_creatable
    from ..config import design_config, load_design_config
    from ..design.pipeline import run_design_pipeline
    from ..design.scenes import make_scene
    from ..errors import InputError

    rows = args.rows or list(PAPER_TABLE1)
    unknown = [r for r in rows if r not in PAPER_TABLE1]
    if unknown:
        raise InputError(f"bench: unknown row(s) {', '.join(unknown)}; choose from {', '.join(PAPER_TABLE1)}")
    # Refuse a bad file, override or value (in every row's configuration) before any row runs.
    for row in rows:
        design_config(load_design_config(args.config, [*mesh_size(PAPER_TABLE1[row]["scene"], args.size)[2],
                                                       *args.overrides]))
    if args.output:
        check_creatable(args.output)
    with tempfile.TemporaryDirectory(prefix="pneu-bench-") as scratch:
        base = Path(args.output) if args.output else Path(scratch)
        if not args.json:
            print(header())
        for row in rows:
            spec = PAPER_TABLE1[row]
            load = round(os.getloadavg()[0], 1)  # the machine may be shared: say how busy it was
            coarse, bound, preset = mesh_size(spec["scene"], args.size)
            # The user's --set comes after the size's overrides, so it wins.
            config = load_design_config(args.config, [*preset, *args.overrides])
            scene = make_scene(spec["scene"], coarse=coarse)
            max_volume = scene.max_tet_volume if bound == "scene" else None
            content = run_design_pipeline(scene.rest_vertices, scene.faces, scene.targets, scene.target_names,
                                          base / row, config, max_volume=max_volume, mode=spec["mode"], quiet=True,
                                          log=lambda line, row=row: print(f"  {row}: {line}", file=sys.stderr))
            ours = content["table1"]
            continuous = content.get("palette", {}).get("continuous_hausdorff")
            cpu = content.get("timings", {}).get("optimization_cpu")
            mesh = (("coarse" if coarse else "full") + (" scene, its TetGen bound" if bound == "scene" else
                                                         " scene, quality only")
                    + "".join(f", {o}" for o in preset))
            if args.json:
                print(json.dumps({"row": row, "ours": ours, "continuous_hausdorff": continuous, "cpu_seconds": cpu,
                                  "load_average": load, "mesh": mesh,
                                  "paper": dict(zip(COLUMNS, spec["row"], strict=True))}))
            else:
                print(format_row(row, ours, spec["row"], cpu, load, continuous) + f"   ({mesh})")
                sys.stdout.flush()
    return 0


# The paper's setting, before the user's --set: no supply bound, and strength not in the objective.
PAPER_SETTINGS = ("optimize.max_pressure=0", "optimize.strength_limit=false")


def mesh_size(scene: str, size: str) -> tuple[bool, str | None, tuple[str, ...]]:
    """``(coarse, bound, overrides)`` of a scene at ``size`` (one of :data:`SIZES`): ``bound`` is
    ``"scene"`` for the scene's own TetGen volume bound, None for quality meshing only;
    ``overrides`` are ``key=value`` configuration overrides (before the user's ``--set``)."""
    coarse, bound, overrides = (True, None, ()) if size == "coarse" else (False, "scene", ()) if size == "full" \
        else PAPER_SIZE.get(scene, (False, "scene", ()))
    # Table 1 is the paper's, whose pressures are unbounded and whose objective knows no strength:
    # neither the rig's supply nor the materials' limits are its settings (docs/printable.md has
    # the design within both).
    return coarse, bound, (*PAPER_SETTINGS, *overrides)


def header() -> str:
    return (f"{'row':21s} {'':5s} {'#vert':>6s} {'#tet':>6s} {'#bvert':>6s} {'#tgt':>4s} {'#ch':>3s} "
            f"{'#var':>5s} {'#it':>4s} {'time s':>8s}  {'Hausdorff':s}")


def format_row(row: str, ours: dict[str, Any], paper: tuple[Any, ...], cpu: float | None = None,
               load: float | None = None, continuous: list[float] | None = None) -> str:
    """Two lines: ours and the paper's, plus the speed-up, the Hausdorff verdict, the
    optimization's CPU time and the load average when the row started. Ours is the printed
    design's (on the palette); ``continuous`` the continuous optimum's before the palette stage."""
    def line(label: str, values: tuple[Any, ...], name: str) -> str:
        hausdorff = ", ".join(f"{h:.2e}" for h in values[8])
        return (f"{name:21s} {label:5s} {values[0]:6d} {values[1]:6d} {values[2]:6d} {values[3]:4d} {values[4]:3d} "
                f"{values[5]:5d} {values[6]:4d} {values[7]:8.1f}  {hausdorff}")

    mine = tuple(ours[c] for c in COLUMNS)
    speedup = paper[7] / max(ours["seconds"], 1e-9)
    better = all(h <= p for h, p in zip(ours["hausdorff"], paper[8], strict=True))
    extra = ""
    if continuous:
        extra += f", continuous optimum {', '.join(f'{h:.2e}' for h in continuous)}"
    if cpu is not None:
        extra += f", CPU {cpu:.1f} s"
    if load is not None:
        extra += f", load {load}"
    return (line("ours", mine, row) + f"   speed-up {speedup:.1f}x, Hausdorff {'<=' if better else '>'} paper{extra}\n"
            + line("paper", paper, ""))
