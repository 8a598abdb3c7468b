"""``pneu firmware``: build the valve-array firmware, or run it in simavr on a pty."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("firmware", help="build the valve-array firmware or run it in simavr")
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    actions.add_parser("build", help="make -C firmware (avr-gcc + arduino-core-avr; output in firmware/build/)")
    sim = actions.add_parser(
        "sim", help="run the built firmware in simavr; prints the pty path on its first line",
        description="Runs until Ctrl-C. Connect with `pneu valves --port PTY --settle 0 status`.")
    sim.add_argument("--pin-log", default=None, help="write valve pin changes as CSV t_ms,pin,value (simulated ms)")
    sim.add_argument("--link", default=None,
                     help="symlink to create for the pty (default: the pty's own /dev/pts path)")
    sim.add_argument("--speed", type=float, default=1.0,
                     help="at most this many simulated seconds per wall second (0: as fast as possible)")
    sim.add_argument("--duration", type=float, default=0.0, help="stop after this many simulated s (0: never)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import signal
    import subprocess
    import sys

    from ..actuate.simulator import FIRMWARE_ELF, HARNESS, build_firmware
    from ..atomic import check_creatable
    from ..errors import InputError

    if args.action == "build":
        elf = build_firmware(quiet=False)
        print(elf)
        return 0
    if not 0 <= args.speed < float("inf"):
        raise InputError(f"--speed: {args.speed} must be >= 0 and finite (0: as fast as possible)")
    if not 0 <= args.duration < float("inf"):
        raise InputError(f"--duration: {args.duration} must be >= 0 s and finite (0: never stop)")
    if args.pin_log:
        check_creatable(args.pin_log, "--pin-log")
    if args.link:
        check_creatable(args.link, "--link")
    build_firmware()
    cmd = [str(HARNESS), str(FIRMWARE_ELF), "--speed", repr(args.speed), "--duration", repr(args.duration)]
    if args.pin_log:
        cmd += ["--pin-log", args.pin_log]
    if args.link:
        cmd += ["--link", args.link]
    sys.stdout.flush()
    proc = subprocess.Popen(cmd)

    def forward(signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    # SIGTERM stops the harness cleanly too (it flushes its pin log and removes its link).
    previous = signal.signal(signal.SIGTERM, forward)
    try:
        return proc.wait()
    except KeyboardInterrupt:
        proc.terminate()
        proc.wait()
        return 0
    finally:
        signal.signal(signal.SIGTERM, previous)
