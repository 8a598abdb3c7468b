"""``pneu info``: where things are and which optional accelerators are active."""

from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("info", help="print versions, the config directory and the sparse solver in use")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy
    import scipy

    from .. import __version__
    from ..config import config_dir
    from ..fem.linear_solvers import backend_name

    info: dict[str, object] = {
        "pneu_ros": __version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "config_dir": str(config_dir()),
        "sparse_solver": backend_name(),
    }
    if args.json:
        print(json.dumps(info))
    else:
        for key, value in info.items():
            print(f"{key:14s} {value}")
    return 0
