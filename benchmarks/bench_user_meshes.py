"""User-like meshes (issue 15): every shape of tests/user_corpus.py through the whole design.

Usage: ``.venv/bin/python benchmarks/bench_user_meshes.py [SHAPE ...] [-o DIR] [--set KEY=VALUE]``

Each shape is written to OBJ files as a user would hand them over (seams, quads, metres left
in), read by :func:`pneu_ros.design.pipeline.read_design_inputs` (cleaning and checks: the
"set-up" column), then designed with the default configuration. A shape the feasibility
check of Sec. 4.2 refuses is a row too, with its reason. Prints a Markdown table: vertices
and tets, seconds per stage, optimizer iterations and why the optimizer stopped, the strength
penalty's share of the final objective (the strength limit is on in ``pneu design``), the
Hausdorff distance per target relative to the bounding-box diagonal, and whether it meets
issue 15's bound of 2e-2.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from user_corpus import SHAPES  # noqa: E402

from pneu_ros.config import load_design_config  # noqa: E402
from pneu_ros.design.pipeline import read_design_inputs, run_design_pipeline  # noqa: E402
from pneu_ros.errors import InputError, RefusedError  # noqa: E402
from pneu_ros.optimize.bundle import strength_limit_line, strength_share  # noqa: E402

HAUSDORFF_BOUND = 2e-2


def run_shape(name: str, directory: Path, overrides: list[str]) -> dict[str, object]:
    shape = SHAPES[name]()
    rest_path, target_paths = shape.write(directory / "input")
    row: dict[str, object] = {"shape": name, "kind": shape.kind}
    start = time.perf_counter()
    lines: list[str] = []
    rest, faces, targets, names = read_design_inputs(rest_path, target_paths, units=shape.units, log=lines.append)
    from pneu_ros.design.chambers import validate_inputs

    validate_inputs(rest, faces, targets, target_names=names)
    row["setup"] = time.perf_counter() - start
    row["vertices"] = len(rest)
    row["cleaning"] = lines[0].split(": ", 1)[-1] if lines else ""
    stages: dict[str, float] = {}

    def log(line: str) -> None:
        print(f"  {name}: {line}", file=sys.stderr, flush=True)
        stage, _, rest_of_line = line.partition(": ")
        if " in " in rest_of_line and rest_of_line.endswith(" s"):
            stages[stage] = float(rest_of_line.rsplit(" in ", 1)[1][:-2])
        if stage == "frame":
            row["tets"] = int(rest_of_line.split(" groups, ")[1].split(" tets")[0])

    try:
        content = run_design_pipeline(rest, faces, targets, names, directory / "design",
                                      load_design_config(overrides=overrides), quiet=True, log=log)
    except RefusedError as exc:
        row["refused"] = " ".join(str(exc).split())
        return row | {"stages": stages}
    table = content["table1"]
    row |= {"stages": stages, "iterations": table["n_iteration"], "hausdorff": table["hausdorff"],
            "stop": content["optimization"]["stop_reason"], "strength_share": strength_share(content),
            "held_back": strength_limit_line(content) is not None}
    return row


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("shapes", nargs="*", help=f"shapes (default: all): {', '.join(SHAPES)}")
    parser.add_argument("-o", "--output", help="keep each shape's inputs and design in DIR/<shape>")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="configuration override")
    args = parser.parse_args(argv)
    unknown = [s for s in args.shapes if s not in SHAPES]
    if unknown:
        print(f"bench_user_meshes: unknown shape(s) {', '.join(unknown)}; known: {', '.join(SHAPES)}", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        base = Path(args.output or scratch)
        for name in args.shapes or list(SHAPES):
            try:
                rows.append(run_shape(name, base / name, args.set))
            except InputError as exc:
                rows.append({"shape": name, "kind": SHAPES[name].__doc__ or "", "error": " ".join(str(exc).split())})
    print(f"load average {os.getloadavg()[0]:.1f}, {os.cpu_count()} cores")
    print("| shape | what makes it hard | #vert | #tet | set-up (s) | chambers (s) | frame (s) | optimize (s) | "
          "#iteration | stop | strength share | Hausdorff | met (<= 2e-2) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    failed = 0
    for row in rows:
        stages = row.get("stages", {})
        assert isinstance(stages, dict)
        cells = [str(row["shape"]), str(row["kind"]), str(row.get("vertices", "-")), str(row.get("tets", "-")),
                 f"{row['setup']:.1f}" if "setup" in row else "-"]
        cells += [f"{stages[s]:.1f}" if s in stages else "-" for s in ("chambers", "frame", "optimize")]
        if "error" in row or "refused" in row:
            cells += ["-", "-", "-", str(row.get("error", row.get("refused"))),
                      "refused" if "refused" in row else "**error**"]
            failed += "error" in row
        else:
            hausdorff = list(row["hausdorff"])  # type: ignore[call-overload]
            met = max(hausdorff) <= HAUSDORFF_BOUND
            failed += not met
            share = f"{100 * float(row['strength_share']):.0f} %" + (" (holds it back)" if row["held_back"] else "")
            cells += [str(row["iterations"]), str(row["stop"]), share, ", ".join(f"{h:.2e}" for h in hausdorff),
                      "yes" if met else "**no**"]
        print("| " + " | ".join(cells) + " |")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
