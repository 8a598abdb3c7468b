"""``pneu graph``: start the node graph as processes, with config/graph.yaml's parameters."""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..graph import GraphSpec


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "graph", help="start the ROS 2 node graph as processes (stands in for the launch file)",
        description="Starts design_node, simulation_node, pose_sequencer_node and valve_driver_node with the "
                    "parameters of config/graph.yaml (or --params). Ctrl-C stops them; the valve driver vents.")
    p.add_argument("--params", default=None, metavar="YAML", help="ROS 2 parameter file (default config/graph.yaml)")
    p.add_argument("--bundle", default=None, metavar="DIR", help="design bundle for design_node and simulation_node")
    port = p.add_mutually_exclusive_group()
    port.add_argument("--port", default=None, metavar="URL", help="valve array: pyserial URL or emulator://")
    port.add_argument("--sim", action="store_true", help="run the firmware in simavr and drive it over its pty")
    p.add_argument("--pin-log", default=None, metavar="CSV", help="with --sim: write the valve pin changes here")
    p.add_argument("--sequence", default=None, metavar="YAML",
                   help="pose sequence for pose_sequencer_node, started once the valve driver has its design "
                        "and V(p) curves")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--namespace", default="", metavar="NS",
                   help="ROS 2 namespace of the graph's nodes, topics and services (e.g. rig_a: /rig_a/pneu/...), "
                        "so that two rigs can run side by side")
    p.add_argument("--log-dir", default="graph_logs", metavar="DIR", help="one log file per node (default graph_logs)")
    p.set_defaults(func=run, handles_stop_signals=True)


def run(args: argparse.Namespace) -> int:
    import contextlib
    import faulthandler
    import time
    from pathlib import Path

    from ..actuate.sequence import check_sequence_against_bundle, load_sequence
    from ..errors import InputError
    from ..graph import STACK_DUMP_SIGNAL, GraphProcesses, GraphSpec, normalized_namespace
    from .main import StopSignals

    # As in every node (nodes/runner.py): `kill -USR1` writes where each thread of this process is,
    # to stderr, even one stuck in native code; for a graph that no longer answers Ctrl-C.
    faulthandler.register(STACK_DUMP_SIGNAL, file=2, all_threads=True)  # fd 2, even under a capture of sys.stderr

    overrides: dict[str, dict[str, object]] = {"valve_driver_node": {"autostart": True}}
    if args.bundle:
        bundle = Path(args.bundle).resolve()
        if not (bundle / "design.json").is_file():
            raise InputError(f"--bundle {args.bundle}: no design.json; make one with `pneu design`")
        overrides["design_node"] = {"bundle_path": str(bundle)}
        overrides["simulation_node"] = {"bundle_path": str(bundle)}
    if args.sequence:
        sequence = Path(args.sequence).resolve()
        if not sequence.is_file():
            raise InputError(f"--sequence {args.sequence}: no such file")
        # Refused here, before any node starts, rather than in a node's log after it has.
        if args.bundle:
            check_sequence_against_bundle(args.sequence, bundle)
        else:
            load_sequence(args.sequence)
        overrides["pose_sequencer_node"] = {"sequence_file": str(sequence)}
    if args.duration is not None and args.duration <= 0:
        raise InputError(f"--duration: must be > 0, got {args.duration}")
    normalized_namespace(args.namespace)  # refused before the simulator or any node starts

    # SIGINT and SIGTERM (kill, a supervisor) are only noted (StopSignals) and the graph stops at its
    # next check: every node is stopped and the valve driver vents; the nodes, in their own
    # sessions, would otherwise outlive this process. A second signal during the stop changes
    # nothing.
    with StopSignals() as stop, contextlib.ExitStack() as stack:
        if args.sim:
            from ..actuate.simulator import FirmwareSimulator
            from ..nodes.graph_client import GraphClient

            simulator = stack.enter_context(FirmwareSimulator(pin_log=args.pin_log))
            overrides["valve_driver_node"]["port"] = simulator.pty_path
            # The holds are timed on the firmware's clock: it falls behind the wall clock when
            # the machine is busy, and holds timed on the wall would shrink for the firmware.
            overrides.setdefault("pose_sequencer_node", {})["use_sim_time"] = True
            clock = GraphClient("pneu_graph_clock", listen=False)
            stack.callback(clock.close)
            clock.publish_clock(lambda: simulator.sim_time_ms() / 1000.0)
            print(f"firmware in simavr on {simulator.pty_path}; /clock follows its simulated time")
        elif args.port:
            overrides["valve_driver_node"]["port"] = args.port
        spec = GraphSpec.from_file(args.params, overrides, namespace=args.namespace)
        if args.bundle:
            # Refused here, not as targets the driver refuses one by one once the graph runs.
            supply = rig_supply_pressure(spec)
            check_bundle_within_supply(bundle, supply)
            if args.sim:
                print(f"simulated tank regulated at {supply / 1e3:.1f} kPa gauge (the rig's supply)")
        graph = stack.enter_context(GraphProcesses(spec, args.log_dir))
        print(f"graph started: {', '.join(spec.nodes)}; logs in {Path(args.log_dir).resolve()}; Ctrl-C stops")
        if not args.sequence:
            print(f"no --sequence: drive it by publishing a sequence to {spec.namespace}/pose_sequencer_node/script "
                  f"and calling {spec.namespace}/pose_sequencer_node/start (README, \"Scripting a sequence\"), "
                  "or restart with --sequence FILE")
        started = time.monotonic()

        def running() -> bool:
            graph.check()
            return not stop() and (args.duration is None or time.monotonic() - started < args.duration)

        if args.sequence and running():
            start_sequence_when_ready(running, spec.namespace)
        while running():
            time.sleep(0.2)
        codes = graph.stop()
        print("stopped: " + ", ".join(f"{node} {code}" for node, code in codes.items()))
        for node, code in codes.items():
            if code != 0:
                print(f"{node} exited with {exit_description(code)}; the end of {graph.log_dir / node}.log:")
                print("\n".join(f"  | {line}" for line in graph.log_tail(node)))
    return 0 if all(code == 0 for code in codes.values()) else 1


def exit_description(code: int) -> str:
    """``code`` as a person reads it: ``code 2``, or ``signal 6 (SIGABRT)`` for a negative one."""
    import signal

    if code >= 0:
        return f"code {code}"
    try:
        return f"signal {-code} ({signal.Signals(-code).name})"
    except ValueError:
        return f"signal {-code}"


def start_sequence_when_ready(running: Callable[[], bool], namespace: str = "") -> None:
    """Start the pose sequencer once the valve driver has a design and its V(p) curves.

    Pose targets are volatile, so a sequence started before the driver is ready would be lost;
    the sequencer therefore does not autostart in config/graph.yaml and is started from here.
    """
    from ..errors import PneuError
    from ..nodes import topics
    from ..nodes.graph_client import GraphClient

    client = GraphClient("pneu_graph_starter", namespace=namespace)
    try:
        print("waiting for the valve driver (design and V(p) curves) before starting the sequence")
        while running():
            try:
                client.wait_for_driver_ready(timeout=1.0)
            except PneuError:
                continue
            client.call_trigger(topics.SEQUENCER_START_SERVICE)
            print("sequence started")
            return
    finally:
        client.close()


def rig_supply_pressure(spec: GraphSpec) -> float:
    """The supply (Pa gauge) the graph's valve driver will use: its ``supply_pressure`` parameter,
    or (0) the calibration file's, the same number the design bounds its pressures by."""
    from ..actuate.hardware import calibration_file_of, load_calibration

    value = float(spec.parameter("valve_driver_node", "supply_pressure") or 0.0)
    if value > 0:
        return value
    return load_calibration(calibration_file_of(
        spec.parameter("valve_driver_node", "hardware_file") or None,
        spec.parameter("valve_driver_node", "calibration_file") or None)).supply_pressure


def check_bundle_within_supply(bundle: str | os.PathLike[str], supply: float) -> None:
    """Refuse (InputError, one line) a design whose pressures the rig's supply cannot reach."""
    from ..errors import InputError
    from ..optimize.bundle import load_design_bundle

    design = load_design_bundle(bundle)
    for name, row in zip(design.target_names, design.pressures, strict=True):
        if float(row.max(initial=0.0)) > supply * (1 + 1e-9):
            raise InputError(f"--bundle {bundle}: target {name!r} asks {float(row.max()) / 1e3:.1f} kPa gauge, above "
                             f"the rig's supply {supply / 1e3:.1f} kPa (calibration supply_pressure, or "
                             "valve_driver_node.supply_pressure); design with the default optimize.max_pressure: "
                             "supply, or raise the regulator and supply_pressure")
