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
import threading
from collections.abc import Callable, Sequence
from types import FrameType
from typing import Any, NoReturn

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


#: The signals that stop a command. While ``pneu`` starts (the subcommands' imports, argument
#: parsing) they are blocked: a SIGINT then waits in the kernel until the command can take it,
#: instead of raising KeyboardInterrupt inside an import, where Python may print "Exception
#: ignored" and drop it (a recorder then never stopped: benchmarks/bench_bag_record_stop.py).
STOP_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})

# What signal.signal takes and returns: a function, SIG_DFL or SIG_IGN, or None (not set from Python).
_Handler = Callable[[int, FrameType | None], Any] | int | None


def unblock_stop_signals() -> None:
    """Let :data:`STOP_SIGNALS` in (one that came meanwhile is delivered now). A command that
    handles its own signals (``set_defaults(handles_stop_signals=True)``) calls it once its handlers
    are in place; for every other command :func:`main` calls it before the command runs."""
    if threading.current_thread() is threading.main_thread():
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


class StopSignals:
    """While entered, SIGINT and SIGTERM only record that a stop was asked for (``stop()`` turns
    true); on exit the previous handlers are back.

    A command then stops where it checks, never in the middle of a step: Python's SIGINT
    handler raises KeyboardInterrupt wherever the main thread is (an import, ``rclpy.init``,
    the node's construction, the writer's close), which left a recorder half-started or half-
    stopped, and where an exception cannot propagate it is lost ("Exception ignored in ...":
    `pneu graph` then ran on after Ctrl-C). A repeated signal changes nothing. Outside the main
    thread (where Python cannot install handlers) nothing is installed. Used by ``pneu bag
    record`` and ``pneu graph`` (``handles_stop_signals``).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: int | None = None
        self._previous: dict[int, _Handler] = {}

    def __call__(self) -> bool:
        return self.received is not None

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for number in self.SIGNALS:
                self._previous[number] = signal.signal(number, self._on_signal)
        # `pneu` held them back until now (cli/main.py): one sent while it started is taken here.
        unblock_stop_signals()
        return self

    def __exit__(self, *exc_info: object) -> None:
        for number, previous in self._previous.items():
            # None: the previous handler was not installed from Python; the default is the nearest.
            signal.signal(number, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()

    def _on_signal(self, number: int, _frame: object) -> None:
        if self.received is None:
            self.received = number


def main(argv: Sequence[str] | None = None) -> int:
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous_mask = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS) if in_main_thread else None
    try:
        return _run(argv)
    finally:
        if previous_mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous_mask)


def _run(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        unblock_stop_signals()
        parser.print_help()
        return 0
    # Ctrl-C interrupts every command, even when SIGINT came in ignored (a background job of a
    # non-interactive shell inherits SIG_IGN, and Python keeps an inherited SIG_IGN): `pneu graph`
    # and `pneu demo` stop and vent on it.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        if not getattr(args, "handles_stop_signals", False):
            unblock_stop_signals()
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
