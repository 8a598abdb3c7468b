"""Soak of the node graph against the firmware in simavr: no sequence step may be lost (issue 21.7).

    .venv/bin/python benchmarks/bench_graph_soak.py [--steps 10000] [--hold 0.1] [--out DIR]

Starts design_node (a synthetic one-chamber bundle), pose_sequencer_node (on the firmware's
clock) and valve_driver_node against the firmware in simavr, plays ``--steps`` steps alternating
the target and rest, and traces every step from the target the sequencer published to the valve
command the driver sent and the valve that opened in the simulator's pin log. The harness is
tests/nodes/graph_soak.py, which tests/nodes/test_graph_soak.py runs for 50 steps of 0.3 s. Prints one
markdown table; the raw trace (targets, commands, pin openings, received frames) and the node
logs are kept in ``--out``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "nodes"))
import graph_soak  # noqa: E402

from pneu_ros.cli.demo import MAX_DOMAIN, MIN_DOMAIN  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10000, help="sequence steps (default 10000)")
    parser.add_argument("--hold", type=float, default=0.1, help="s each step is held (default 0.1; every "
                        f"{graph_soak.BLOCK_STEPS}th step, a rest, is held past the full vent)")
    parser.add_argument("--out", default=None, metavar="DIR", help="keep the trace and the logs here")
    parser.add_argument("--ros-domain", type=int, default=None, metavar="N",
                        help=f"ROS domain, {MIN_DOMAIN}..{MAX_DOMAIN} (default: one from the process id)")
    parser.add_argument("--with-simulation", action="store_true",
                        help="also run simulation_node, and let the driver use its V(p) sweep")
    args = parser.parse_args()
    if args.steps < 2 or not 0.0 < args.hold <= 10.0:
        parser.error("--steps must be >= 2 and --hold in (0, 10] s")
    domain = (args.ros_domain if args.ros_domain is not None
              else MIN_DOMAIN + os.getpid() % (MAX_DOMAIN - MIN_DOMAIN + 1))
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="pneu-soak-"))
    from pneu_ros.actuate.simulator import build_firmware

    build_firmware()
    bundle = graph_soak.synthetic_bundle(out / "bundle")
    report = graph_soak.run_soak(bundle, out, args.steps, args.hold, domain, with_simulation=args.with_simulation,
                                 say=lambda line: print(line, file=sys.stderr))
    print(graph_soak.table(report))
    print()
    print(f"not published: {report.not_published[:20]}; no command: {report.not_commanded[:20]}; "
          f"no valve opening: {report.no_pulse[:20]}; stray openings: {report.stray_edges}; "
          )
    for line in report.driver_complaints[:10]:
        print(f"driver: {line}")
    print(f"trace and logs: {out}")
    return 0 if not report.lost and report.duplicates == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
