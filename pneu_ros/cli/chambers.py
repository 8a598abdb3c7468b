"""``pneu chambers``: rest + target surfaces -> rigid regions and pneumatic chambers (Sec. 4.1-4.2)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "chambers",
        help="find the rigid regions and pneumatic chambers for a rest surface and its targets",
        description="Tetrahedralize REST, deform it to every TARGET (same connectivity) with the softest "
                    "material, detect always-rigid regions, cluster the chambers and build their surfaces "
                    "with walls of at least chambers.wall_thickness (6 mm). Writes DIR/chambers.json, "
                    "DIR/chamber_<i>.obj (mm), DIR/deformed_<target>.vtu (mm), DIR/chambers.png and "
                    "DIR/layout.npz. A target that cannot be realized pneumatically exits with code 2.")
    p.add_argument("rest", metavar="REST", help="rest surface (OBJ/STL/PLY/MSH/VTU), closed and outward oriented")
    p.add_argument("targets", nargs="+", metavar="TARGET", help="target surfaces with the rest surface's connectivity")
    p.add_argument("-o", "--output", required=True, help="output directory")
    p.add_argument("--units", default="mm", choices=("mm", "m"), help="length unit of the input files (default mm)")
    p.add_argument("--fixed-indices", metavar="FILE",
                   help="extra anchored vertices: a text file of 0-based rest vertex indices")
    p.add_argument("--config", help="design configuration YAML (default: the shipped config/design.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a configuration value, e.g. chambers.wall_thickness=0.005 (m)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _read_indices(path: str, n: int) -> NDArray[np.bool_]:
    import numpy as np

    from ..config import read_text_bounded
    from ..errors import InputError

    text = read_text_bounded(path)
    try:
        indices = np.array([int(token) for token in text.replace(",", " ").split()], dtype=np.int64)
    except ValueError:
        raise InputError(f"{path}: expected whitespace-separated integer vertex indices") from None
    if not len(indices):
        raise InputError(f"{path}: holds no vertex index")
    if len(indices) and (indices.min() < 0 or indices.max() >= n):
        raise InputError(f"{path}: vertex indices must lie in [0, {n}), got [{indices.min()}, {indices.max()}]")
    mask = np.zeros(n, dtype=bool)
    mask[indices] = True
    return mask


def run(args: argparse.Namespace) -> int:
    import sys

    from ..atomic import atomic_directory, check_creatable
    from ..config import build_params, load_design_config
    from ..design.chambers import ChamberParams, build_chamber_layout
    from ..design.pipeline import read_design_inputs
    from ..errors import InputError

    config = load_design_config(args.config, args.set)
    params = build_params(ChamberParams, config.get("chambers"), "chambers")
    check_creatable(args.output)
    cleaned: list[str] = []
    rest, faces, targets, names = read_design_inputs(args.rest, args.targets, units=args.units, log=cleaned.append)
    for line in cleaned if not args.quiet else ():
        print(f"pneu chambers: {line}", file=sys.stderr)
    if args.fixed_indices and cleaned:
        raise InputError(f"--fixed-indices: {args.rest} was cleaned on reading ({cleaned[0].split(': ', 1)[-1]}), "
                         "so indices into the file no longer apply; weld the file first")
    fixed = _read_indices(args.fixed_indices, len(rest)) if args.fixed_indices else None
    layout = build_chamber_layout(rest, faces, targets, params=params, fixed=fixed, target_names=names,
                                  quiet=args.quiet)
    with atomic_directory(args.output) as staging:
        layout.save(staging)
    summary = layout.summary()
    chambers = ", ".join(f"{c['index']}: {c['rest_volume_m3'] * 1e9:.0f} mm^3 -> {c['inflating_target_name']}"
                         for c in summary["chambers"])
    print(f"{args.output}: {summary['n_chambers']} chamber(s) ({chambers}); min wall "
          f"{layout.min_wall_thickness * 1e3:.2f} mm; {summary['always_rigid_tets']} always-rigid of "
          f"{summary['n_tets']} tets")
    for volume, target in layout.dropped_regions:
        print(f"note: an inflating region of {volume * 1e9:.0f} mm^3 (target {names[target]}) is too thin for "
              f"{params.wall_thickness * 1e3:g} mm walls and stays soft")
    return 0
