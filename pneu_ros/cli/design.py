"""``pneu design``: rest + target surfaces → chambers → frame → materials and pressures (a bundle)."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "design", help="design a soft pneumatic object: chambers, frame, materials and pressures",
        description=(
            "Run the whole design pipeline on a rest surface and K target surfaces with the same "
            "connectivity (OBJ/STL/PLY, millimetres unless --units m): chamber construction, frame "
            "and design mesh, then the material and pressure optimization. Writes a design bundle "
            "into DIR (design.json with pressures in Pa gauge, design_mesh.vtu, simulated surfaces "
            "in mm, error heat map). Stages already finished in DIR with the same inputs and "
            "configuration are resumed, not recomputed."))
    p.add_argument("rest", metavar="REST", help="rest surface file")
    p.add_argument("targets", metavar="TARGET", nargs="+", help="target surface file(s), same connectivity as REST")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output bundle directory")
    p.add_argument("--config", metavar="FILE", help="design configuration YAML (default: config/design.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a configuration value, e.g. optimize.alpha=0.01 (SI units: m, Pa)")
    p.add_argument("--units", choices=("mm", "m"), default="mm", help="units of the input surfaces (default mm)")
    p.add_argument("--max-volume", type=float, default=None, metavar="V",
                   help="TetGen volume bound of the design mesh, in input units cubed (default: quality only)")
    p.add_argument("--mode", choices=("frame", "homogeneous", "full-space"), default="frame",
                   help="material unknowns: frame groups (the paper), none (homogeneous), or "
                        "optimize.full_space_groups k-means clusters of the whole volume (Sec. 8 baseline)")
    p.add_argument("--materials", metavar="FILE",
                   help="printer palette YAML for the palette stage and the strength limits "
                        "(default config/materials.yaml)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import math
    import sys
    import time
    from pathlib import Path

    from ..config import design_config, load_design_config
    from ..design.pipeline import check_output_directory, read_design_inputs, run_design_pipeline
    from ..errors import InputError
    from ..optimize.bundle import design_headlines
    from ..optimize.palette import load_palette
    from ..units import length_scale

    config = load_design_config(args.config, args.overrides)
    design_config(config)  # every section's ranges, before any work
    palette = load_palette(args.materials)

    def say(line: str) -> None:
        if not args.quiet:
            print(f"pneu design: {line}", file=sys.stderr)

    max_volume = None
    if args.max_volume is not None:
        if not 0 < args.max_volume < math.inf:
            raise InputError(f"--max-volume: must be a finite number > 0, got {args.max_volume}")
        max_volume = args.max_volume * length_scale(args.units) ** 3
    check_output_directory(args.output)  # before the inputs are read and cleaned: that is work already
    rest_v, rest_f, targets, names = read_design_inputs(args.rest, args.targets, units=args.units, log=say)

    progress = None
    if not args.quiet and not sys.stderr.isatty():
        # No progress bar in a log file: one line per accepted iteration instead, so that a run
        # of an hour shows how it is going.
        started = time.perf_counter()

        def progress(stage: str, iteration: int, objective: float, hausdorff: float) -> None:
            if iteration == 0:
                return  # a stage starts; `say` already names it when it ends
            say(f"{stage}: iteration {iteration}, objective {objective:.4e}, largest Hausdorff "
                f"{hausdorff:.3e} ({time.perf_counter() - started:.0f} s)")

    content = run_design_pipeline(rest_v, rest_f, targets, names, args.output, config, max_volume=max_volume,
                                  mode=args.mode, quiet=args.quiet, log=say, progress=progress, palette=palette)
    table = content["table1"]
    print(f"{Path(args.output)}: {table['n_chamber']} chamber(s), {table['n_var_mat']} material groups, "
          f"{table['n_iteration']} iterations, {table['seconds']:.1f} s, Hausdorff "
          f"{', '.join(f'{h:.2e}' for h in table['hausdorff'])} of the diagonal")
    for line in design_headlines(content):
        print(f"  {line}")
    return 0
