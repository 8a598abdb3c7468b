"""``pneu frame``: the frame structure and the design tet mesh from a saved chamber layout."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "frame",
        help="build the frame structure and the design tet mesh from a chamber layout directory",
        description=(
            "Reads CHAMBERS_DIR (written by `pneu chambers`), builds a quad layout along the principal "
            "Green strain directions on every chamber, its wireframe (paper Sec. 4.3) and the design tet "
            "mesh (Sec. 5.1). Writes DIR/frame.obj (mm), DIR/frame.png, DIR/frame.json (metrics), "
            "DIR/design_mesh.vtu (mm; cell data region, kind, group), design_mesh.npz and design_mesh.json."
        ),
    )
    p.add_argument("chambers_dir", metavar="CHAMBERS_DIR", help="directory written by `pneu chambers`")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory")
    p.add_argument("--config", help="design configuration YAML (default: the shipped config/design.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="frame.KEY=VALUE",
                   help="override a configuration value, e.g. frame.edge_length=8e-3 (lengths in m)")
    p.add_argument("--no-picture", action="store_true", help="skip frame.png")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import zipfile
    import zlib
    from pathlib import Path

    from ..atomic import check_creatable
    from ..config import build_params, load_design_config
    from ..design.chambers import ChamberLayout
    from ..design.design_mesh import run_frame_stage
    from ..design.frame import FrameParams
    from ..errors import InputError

    config = load_design_config(args.config, args.set)
    params = build_params(FrameParams, config.get("frame"), "frame")
    check_creatable(args.output)
    arrays = Path(args.chambers_dir) / "layout.npz"
    if arrays.is_file() and not zipfile.is_zipfile(arrays):  # else numpy takes it for a pickle
        raise InputError(f"{arrays}: not a NumPy .npz archive (a chamber layout is written by `pneu chambers`)")
    try:
        layout = ChamberLayout.load(args.chambers_dir)
    except InputError:
        raise
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile, zlib.error) as exc:
        raise InputError(f"{args.chambers_dir}: not a readable chamber layout (written by `pneu chambers`; "
                         f"{type(exc).__name__}: {exc})") from None
    frame, design = run_frame_stage(layout, params, args.output, picture=not args.no_picture)
    table = design.metrics["table1"]
    quality = design.metrics["quality"]
    print(f"{args.output}: {frame.metrics['n_quad_edges']} quad edges; frame edges: mean angle "
          f"{frame.metrics['mean_angle_deg']:.1f} deg, {100 * frame.metrics['length_share_within_tolerance']:.0f} % "
          f"within +-{100 * params.length_tolerance:.0f} % of {params.edge_length * 1e3:g} mm")
    print(f"design mesh: #vert {table['vert']} #tet {table['tet']} #bvert {table['bvert']} "
          f"#chamber {table['chamber']} #var-mat {table['var_mat']}; min dihedral "
          f"{quality['min_dihedral_deg']:.1f} deg, radius-edge max {quality['radius_edge_ratio_max']:.2f}")
    return 0
