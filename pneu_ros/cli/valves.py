"""``pneu valves``: talk to a valve array (real board or ``pneu firmware sim``) over serial."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..actuate.client import ValveArrayClient


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "valves", help="status, timed pulses and vent of a valve array over serial",
        description="Connects (HELLO, then the limits of config/hardware.yaml), runs one action, exits. "
                    "The device's interlocks (pulse cap, inflate budget, minimum off-time, heartbeat) always apply.")
    p.add_argument("--port", required=True, help="pyserial URL: /dev/ttyACM0, a pty path from `pneu firmware sim`, socket://...")
    p.add_argument("--config", default=None, help="hardware YAML (default: config/hardware.yaml)")
    p.add_argument("--settle", type=float, default=None,
                   help="seconds to wait after opening the port (a real board resets; default: the config's "
                        "open_settle_s, or 0 for a pty such as `pneu firmware sim`'s)")
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    actions.add_parser("status", help="print versions, limits, counters and every chamber's state")
    pulse = actions.add_parser("pulse", help="one timed pulse on one chamber")
    pulse.add_argument("chamber", type=int, help="chamber index, 0-based")
    pulse.add_argument("kind", choices=("inflate", "exhaust"), help="which valve to open")
    pulse.add_argument("ms", type=int, help="duration in ms")
    pulse.add_argument("--wait", action="store_true", help="stay connected (heartbeating) until the pulse ends")
    actions.add_parser("vent", help="close every inflation valve, open every exhaust valve")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import time

    from ..actuate.client import ValveArrayClient
    from ..actuate.driver import open_transport
    from ..actuate.hardware import load_hardware_config
    from ..actuate.protocol import ChamberState, FaultFlag

    from ..errors import InputError

    if args.settle is not None and not args.settle >= 0:
        raise InputError(f"--settle: must be >= 0 s, got {args.settle}")
    if args.settle == float("inf"):
        raise InputError("--settle: must be a finite time, got inf")
    # Checked before the port is opened (the device would refuse them too, but only once connected).
    if args.action == "pulse" and args.chamber < 0:
        raise InputError(f"chamber: must be a chamber index >= 0, got {args.chamber}")
    if args.action == "pulse" and args.ms <= 0:
        raise InputError(f"ms: a pulse must last > 0 ms, got {args.ms}")
    cfg = load_hardware_config(args.config)
    s = cfg.serial
    transport = open_transport(args.port, s.baudrate, s.timeout_s, s.retries, s, settle_s=args.settle)
    client = ValveArrayClient(transport, limits=cfg.limits)
    try:
        info = client.connect()
        if args.action == "status":
            st = client.status()
            print(f"firmware {'.'.join(map(str, info.firmware_version))}  protocol {info.protocol_version}  "
                  f"chambers {info.n_chambers}  reset cause {','.join(info.reset_cause_names) or 'none'}")
            print("limits  " + "  ".join(f"{k}={v}" for k, v in info.limits.__dict__.items()))
            flags = [f.name for f in FaultFlag if st.fault_flags & f and f.name]
            print(f"uptime {st.uptime_ms} ms  faults {','.join(flags) or 'none'}  frames ok {st.frames_ok}  "
                  f"crc errors {st.crc_errors}  frame errors {st.frame_errors}  nacks {st.nacks}  "
                  f"duplicates {st.duplicates}  heartbeat trips {st.heartbeat_trips}")
            print("chamber  state            inflate  exhaust  remaining_ms  budget_used_ms  pressure_pa")
            for i, c in enumerate(st.chambers):
                pressure = "-" if c.pressure_raw is None else f"{cfg.sensor.to_pascal(c.pressure_raw):.0f}"
                remaining = "until next" if c.remaining_ms is None else str(c.remaining_ms)
                print(f"{i:7d}  {ChamberState(c.state).name:15s}  {int(c.inflate_open):7d}  {int(c.exhaust_open):7d}  "
                      f"{remaining:>12s}  {c.budget_used_ms:14d}  {pressure:>11s}")
        elif args.action == "pulse":
            if args.kind == "inflate":
                _wait_for_vent(client, args.chamber, info.limits.full_vent_ms)
            client.pulse(args.chamber, args.kind, args.ms)
            print(f"c{args.chamber} {args.kind} {args.ms} ms accepted")
            if args.wait:
                end = time.monotonic() + args.ms / 1000.0 + 0.05
                while time.monotonic() < end:
                    time.sleep(min(s.heartbeat_interval_s, max(end - time.monotonic(), 0)))
                    client.heartbeat()
        else:
            client.vent_all()
            print("venting: every inflation valve closed, every exhaust valve open")
    finally:
        client.close()
    return 0


def _wait_for_vent(client: ValveArrayClient, chamber: int, full_vent_ms: int) -> None:
    """A board that was just reset (opening a real Uno's port resets it) refuses inflates until its
    boot vent has run ``full_vent_ms``, and so does a chamber that a VENT has not yet emptied:
    wait for that rather than be refused. Any other spent budget is the device's to refuse."""
    import sys

    status = client.status()
    if not 0 <= chamber < len(status.chambers):
        return  # the device refuses the chamber by name
    c = status.chambers[chamber]
    if c.budget_used_ms and c.exhaust_open and c.remaining_ms is None:
        print(f"c{chamber} is venting: waiting until it has vented {full_vent_ms} ms", file=sys.stderr)
        client.wait_vented(3.0 * full_vent_ms / 1000.0 + 2.0, chambers=[chamber])
