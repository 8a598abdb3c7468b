"""Entry point of the ``pneu`` command.

Each subcommand is a module ``pneu_ros.cli.<name>`` with ``register(subparsers)``, which adds
its parser and sets ``func(args) -> int``. Heavy imports belong inside ``func`` so that
``pneu --help`` stays fast.

Errors: a :class:`~pneu_ros.errors.PneuError` (bad input, refusal, hardware fault) prints one
line ``pneu <command>: error: ...`` on stderr and exits with code 2, with no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
from collections.abc import Sequence
from typing import NoReturn

from .. import __version__
from ..errors import PneuError

# Order is the order shown in --help.
SUBCOMMANDS: tuple[str, ...] = (
    "demo",
    "scene",
    "design",
    "chambers",
    "frame",
    "simulate",
    "fabricate",
    "bench",
    "graph",
    "bag",
    "valves",
    "firmware",
    "calibrate",
    "info",
)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, like every other error of ``pneu``: the
    usage text is what ``--help`` prints, and a script's log wants the error alone."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="pneu",
        description=(
            "Design, fabricate and actuate soft pneumatic objects (Computational Design and "
            "Fabrication of Soft Pneumatic Objects with Desired Deformations). Input meshes are "
            "in millimetres unless --units says otherwise; pressures are gauge, in Pa."
        ),
    )
    parser.add_argument("--version", action="version", version=f"pneu_ros {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        importlib.import_module(f"{__package__}.{name.replace('-', '_')}").register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 0
    # Ctrl-C interrupts every command, even when SIGINT came in ignored (a background job of a
    # non-interactive shell inherits SIG_IGN, and Python keeps an inherited SIG_IGN): `pneu graph`
    # and `pneu demo` stop and vent on it.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return int(args.func(args) or 0)
    except PneuError as exc:
        message = " ".join(str(exc).split())
        print(f"pneu {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pneu {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
