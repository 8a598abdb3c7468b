"""``pneu fabricate DIR``: printable multi-material files, air channels, split plan and report."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "fabricate", help="write print files (STL per material in mm, 3MF, VTU), channels, split plan and report",
        description=(
            "Turn a design directory written by `pneu design` into files for a multi-material "
            "PolyJet printer (paper Sec. 6): frame groups quantized to the palette "
            "(config/materials.yaml), one 2 mm air channel per chamber routed automatically, one "
            "watertight STL per material (mm), a 3MF with the materials assigned, a VTU, cut "
            "planes and pieces, pictures and report.md. Output: DIR/fabrication/ (written as a whole)."))
    p.add_argument("directory", metavar="DIR", help="design directory (design.json, simulation.npz, frame/)")
    p.add_argument("-o", "--output", metavar="OUT", help="output directory (default DIR/fabrication)")
    p.add_argument("--materials", metavar="FILE", help="palette YAML (default config/materials.yaml)")
    p.add_argument("--config", metavar="FILE",
                   help="design configuration YAML (section fabricate; default config/design.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a configuration value, e.g. fabricate.channel_radius=1.5e-3 (SI units: m)")
    p.add_argument("--port", action="append", default=[], metavar="CHAMBER=X,Y,Z",
                   help="channel exit near this point (mm, the design's frame) for chamber CHAMBER "
                        "(index or name); repeatable; default: found automatically")
    p.add_argument("--no-simulate", action="store_true",
                   help="skip the simulation of the continuous and quantized designs (no Hausdorff)")
    p.add_argument("--no-pictures", action="store_true", help="write no PNG pictures")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def parse_ports(items: list[str], chamber_names: tuple[str, ...]) -> dict[int, tuple[float, float, float]]:
    """``CHAMBER=X,Y,Z`` (mm) items -> ``{chamber index: (x, y, z) m}``."""
    import math

    from ..errors import InputError

    ports: dict[int, tuple[float, float, float]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep:
            raise InputError(f"--port {item!r}: expected CHAMBER=X,Y,Z (mm)")
        if key in chamber_names:
            index = chamber_names.index(key)
        else:
            try:
                index = int(key)
            except ValueError:
                raise InputError(f"--port {item!r}: {key!r} is not a chamber index or one of "
                                 f"{', '.join(chamber_names)}") from None
            if not 0 <= index < len(chamber_names):
                raise InputError(f"--port {item!r}: chamber index {index} out of range [0, {len(chamber_names)})")
        try:
            xyz = tuple(float(v) * 1e-3 for v in raw.split(","))
        except ValueError:
            raise InputError(f"--port {item!r}: coordinates must be three numbers in mm") from None
        if len(xyz) != 3:
            raise InputError(f"--port {item!r}: expected three coordinates X,Y,Z in mm, got {len(xyz)}")
        if not all(math.isfinite(v) for v in xyz):
            raise InputError(f"--port {item!r}: coordinates must be finite numbers in mm")
        ports[index] = xyz
    return ports


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import json
    import sys
    from pathlib import Path

    from ..atomic import check_creatable
    from ..errors import InputError
    from ..config import design_config, load_design_config
    from ..fabricate.bundle import fabricate_bundle
    from ..optimize.palette import load_palette

    # Every input is checked before any work: configuration, palette, ports, then the bundle.
    params = design_config(load_design_config(args.config, args.overrides)).fabricate
    if args.output:
        check_creatable(args.output)
    if args.no_simulate:
        params = dataclasses.replace(params, simulate=False)
    palette = load_palette(args.materials)
    ports = None
    if args.port:
        names_file = Path(args.directory) / "design.json"
        if not names_file.is_file():
            raise InputError(f"{names_file}: no such file (not a design bundle?)")
        try:
            chamber_names = tuple(str(n) for n in json.loads(names_file.read_text())["chamber_names"])
        except (ValueError, OSError, KeyError, TypeError):
            raise InputError(f"{names_file}: unreadable design.json (no chamber_names)") from None
        ports = parse_ports(args.port, chamber_names)

    def say(step: str) -> None:
        if not args.quiet:
            print(f"pneu fabricate: {step}", file=sys.stderr)

    result = fabricate_bundle(args.directory, args.output, params, say, palette=palette, ports=ports,
                              pictures=not args.no_pictures)
    assert result.directory is not None, "fabricate_bundle sets the directory it wrote"
    print(f"{result.directory}: {result.summary_line()}; {len(result.files)} files, report {result.report}")
    for line in json.loads((result.directory / "fabrication.json").read_text()).get("headlines", []):
        print(f"  {line}")
    if not result.all_checks_pass:
        print(f"pneu fabricate: warning: checks failed: {', '.join(result.failed_checks)} (see {result.report})",
              file=sys.stderr)
        return 1
    return 0
