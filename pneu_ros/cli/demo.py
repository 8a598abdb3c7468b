"""``pneu demo``: the main job end to end, on a scene made by code.

1. the scene's rest and target surfaces are written as mm OBJ files, as a user would give them;
2. the design pipeline designs chambers, frame, materials and pressures (a bundle, resumed
   when nothing changed);
3. fabrication writes the printable files and the report;
4. the node graph runs against the real firmware in simavr: the pose sequencer plays the
   scene's sequence, the valve driver times the valves, the simulation node predicts shapes,
   and a bag records every pneu topic;
5. pictures of the predicted shape per pose are drawn from the bag.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

DEFAULT_SCENE = "heart"
# Before the user's --set (which wins): the demo's optimizer stops once an accepted iteration
# lowers the objective by less than 1 % (the design default is 0.1 %). On the coarse heart the
# default ran 32 iterations; from the 14th on, 18 iterations took 4 minutes and moved the
# largest Hausdorff from 1.30e-2 to 1.27e-2 (benchmarks/README.md). The palette stage takes the
# all-at-once snap only, not also the 3-round schedule (2.4 of its 2.7 minutes on the heart, for
# 1.29e-2 -> 1.27e-2).
DEMO_OVERRIDES = ("optimize.relative_decrease_tolerance=1e-2", "optimize.palette_rounds=1")
RECORDED_TOPICS = ("/pneu/design", "/pneu/pose_target", "/pneu/chamber_pressures", "/pneu/valve_commands",
                   "/pneu/valve_state", "/pneu/predicted_surface")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "demo", help="design a scene, fabricate it, and drive it through the ROS graph and the firmware in simavr",
        description="The main job on a built-in scene: design, fabrication files, the node graph against the "
                    "valve-array firmware in simavr, a bag of the run, and pictures of the predicted poses. "
                    "A second run reuses the finished design stages.")
    p.add_argument("--scene", default=DEFAULT_SCENE,
                   help=f"scene name (default {DEFAULT_SCENE}; see pneu scene --list)")
    p.add_argument("--full", action="store_true", help="the scene at the paper's resolution (slow) instead of coarse")
    p.add_argument("-o", "--output", default="out/demo", metavar="DIR", help="output directory (default out/demo)")
    p.add_argument("--hold", type=float, default=1.5, metavar="S", help="seconds each pose is held (default 1.5)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="design configuration override, e.g. optimize.max_iterations=10 (repeatable)")
    p.add_argument("--ros-domain", type=int, default=None, metavar="N",
                   help=f"ROS domain of the demo's graph, {MIN_DOMAIN}..{MAX_DOMAIN} (default: one picked from the "
                        "process id; never the default domain 0, so that the demo drives no one's robot)")
    p.set_defaults(func=run)


# ROS domain ids that are safe on Linux without port clashes (0 excluded: the default domain).
MIN_DOMAIN, MAX_DOMAIN = 1, 101


class _Clock:
    """Prints each line with the seconds since the demo started."""

    def __init__(self) -> None:
        self.started = time.monotonic()

    def __call__(self, line: str) -> None:
        print(f"[{time.monotonic() - self.started:6.1f} s] {line}", flush=True)


def run(args: argparse.Namespace) -> int:
    import sys

    from ..atomic import check_creatable
    from ..config import design_config, load_design_config
    from ..design.pipeline import read_design_inputs, run_design_pipeline
    from ..design.scenes import SCENE_NAMES, make_scene
    from ..errors import InputError
    from ..fabricate import fabricate_bundle

    if args.scene not in SCENE_NAMES:
        raise InputError(f"--scene: {args.scene!r} is not one of {', '.join(SCENE_NAMES)}")
    if not 0 < args.hold < float("inf"):
        raise InputError(f"--hold: must be a finite number > 0 s, got {args.hold}")
    if args.ros_domain is not None and not MIN_DOMAIN <= args.ros_domain <= MAX_DOMAIN:
        raise InputError(f"--ros-domain: must be in {MIN_DOMAIN}..{MAX_DOMAIN}, got {args.ros_domain}")
    config = load_design_config(overrides=[*DEMO_OVERRIDES, *args.overrides])
    design_config(config)  # every stage's ranges, and fabrication's, before anything is written
    check_creatable(args.output)
    out = Path(args.output).resolve()
    out.mkdir(parents=True, exist_ok=True)
    say = _Clock()

    scene = make_scene(args.scene, coarse=not args.full)
    scene_dir = write_scene_files(scene, out / "scene")
    say(f"scene {scene.name}: {len(scene.rest_vertices)} surface vertices, target(s) {', '.join(scene.target_names)}")

    rest, faces, targets, names = read_design_inputs(
        scene_dir / "rest.obj", [scene_dir / f"target_{name}.obj" for name in scene.target_names])
    bundle = out / "design"
    content = run_design_pipeline(rest, faces, targets, names, bundle, config, quiet=not sys.stderr.isatty(),
                                  log=lambda line: say(f"design: {line}"), progress=iteration_lines(say))
    table = content["table1"]
    say(f"design: {table['n_chamber']} chamber(s), {table['n_var_mat']} material groups, {table['n_iteration']} "
        f"iteration(s), Hausdorff {', '.join(f'{h:.2e}' for h in table['hausdorff'])} of the diagonal")

    fabrication = fabricate_bundle(bundle, out / "fabrication", config=config,
                                   progress=lambda step: say(f"fabrication: {step}"))
    say(f"fabrication: {fabrication.summary_line()}")
    assert fabrication.directory is not None, "fabricate_bundle sets the directory it wrote"
    for line in json.loads((fabrication.directory / "fabrication.json").read_text()).get("headlines", []):
        say(f"fabrication: {line}")

    sequence_path = write_demo_sequence(names, args.hold, out / "sequence.yaml")
    run_result = drive_graph(bundle, sequence_path, n_steps=2 * len(names), hold=args.hold, out=out, say=say,
                             domain=args.ros_domain)
    say(f"sequence done: {run_result['commands']} valve command(s), {run_result['pin_changes']} valve pin change(s), "
        f"{run_result['surfaces']} predicted surface(s)")

    pictures = draw_bag_poses(out / "run_bag", bundle, out / "poses")
    say(f"pictures: {len(pictures)} predicted pose(s)")

    print("\nWhere everything is:")
    for label, path in (("scene (mm)", scene_dir), ("design bundle", bundle),
                        ("design summary", bundle / "design.json"), ("error heat map", bundle / "error_heatmap.png"),
                        ("fabrication", fabrication.directory),
                        ("report", fabrication.report), ("sequence", sequence_path), ("bag (mcap)", out / "run_bag"),
                        ("valve pin log", out / "valve_pins.csv"), ("node logs", out / "logs"),
                        ("pose pictures", out / "poses")):
        print(f"  {label:16s} {path}")
    return 0


def iteration_lines(say: Callable[[str], None]) -> Callable[[str, int, float, float], None]:
    """The design pipeline's progress as one line per optimizer iteration (the stages' own
    lines come through its log): without a terminal there is no progress bar, and a multi-target
    optimization runs for minutes."""

    def progress(stage: str, iteration: int, objective: float, hausdorff: float) -> None:
        if iteration > 0:
            say(f"design: {stage} iteration {iteration}: objective {objective:.3e}, "
                f"largest Hausdorff {hausdorff:.2e} of the diagonal")

    return progress


def write_scene_files(scene: Any, directory: Path) -> Path:
    """The scene as a user gives it: ``rest.obj`` and ``target_<name>.obj`` in mm (atomic)."""
    from ..atomic import atomic_directory
    from ..design.scenes import write_scene_surfaces

    with atomic_directory(directory) as staging:
        write_scene_surfaces(scene, staging)
    return directory


def write_demo_sequence(target_names: list[str], hold: float, path: Path) -> Path:
    """Each target in turn, back to rest after each: the pose sequencer's YAML."""
    import yaml

    from ..atomic import write_text_atomic

    steps = []
    for name in target_names:
        steps += [{"target": name, "hold": hold}, {"target": "rest", "hold": hold}]
    write_text_atomic(path, yaml.safe_dump({"name": "demo", "loop": False, "steps": steps}, sort_keys=False))
    return path


def drive_graph(bundle: Path, sequence: Path, n_steps: int, hold: float, out: Path,
                say: Callable[[str], None], domain: int | None = None) -> dict[str, int]:
    """Run the four nodes against the firmware in simavr on ROS ``domain`` (None: one from the
    process id), play ``sequence`` once, record a bag."""
    import os
    import shutil
    import sys

    from ..actuate.simulator import FirmwareSimulator, read_pin_log
    from ..errors import PneuError
    from ..graph import GraphProcesses, GraphSpec
    from ..nodes import topics
    from ..nodes.graph_client import GraphClient
    from .graph import check_bundle_within_supply, rig_supply_pressure

    bag, pin_log, logs = out / "run_bag", out / "valve_pins.csv", out / "logs"
    if bag.exists():
        shutil.rmtree(bag)
    logs.mkdir(parents=True, exist_ok=True)
    if domain is None:
        domain = os.getpid() % 90 + 10  # not the default domain: the demo must not drive someone's robot
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    overrides: dict[str, dict[str, Any]] = {
        "design_node": {"bundle_path": str(bundle)}, "simulation_node": {"bundle_path": str(bundle)},
        # On the firmware's clock (published below): simulated time lags the wall on a busy machine.
        "pose_sequencer_node": {"sequence_file": str(sequence), "autostart": False, "use_sim_time": True},
        "valve_driver_node": {"autostart": True}}
    with FirmwareSimulator(pin_log=pin_log) as simulator:
        overrides["valve_driver_node"]["port"] = simulator.pty_path
        say(f"firmware running in simavr on {simulator.pty_path}")
        spec = GraphSpec.from_file(None, overrides)
        # The tank is simulated too, at the rig's supply: the one the design was bounded by.
        supply = rig_supply_pressure(spec)
        check_bundle_within_supply(bundle, supply)
        say(f"simulated tank regulated at {supply / 1e3:.1f} kPa gauge (the rig's supply)")
        with (logs / "bag.log").open("wb") as bag_log:
            recorder = subprocess.Popen([str(Path(sys.executable).parent / "pneu"), "bag", "record", *RECORDED_TOPICS,
                                         "-o", str(bag)], env=env, stdout=bag_log, stderr=subprocess.STDOUT)
            client = GraphClient(domain_id=domain)
            client.publish_clock(lambda: simulator.sim_time_ms() / 1000.0)
            try:
                with GraphProcesses(spec, logs, env=env) as graph:
                    say("graph started; waiting for the valve driver's V(p) curves from the simulation node")
                    client.wait_for_driver_ready(timeout=300.0, check=graph.check)
                    client.call_trigger(topics.SEQUENCER_START_SERVICE)
                    say(f"playing {n_steps} poses, {hold} s each")
                    client.wait_until(lambda: len(client.commands) >= n_steps, n_steps * hold + 60.0,
                                      "the sequence's valve commands", check=graph.check)
                    # The simulation node solves the newest pressures only; the last pose is rest.
                    client.wait_until(lambda: bool(client.surfaces) and not any(client.surfaces[-1].chamber_pressures),
                                      300.0, "the predicted shape of the last pose", check=graph.check)
                    commands, surfaces = len(client.commands), len(client.surfaces)
            finally:
                client.close()
                stop_recorder(recorder)
        if recorder.returncode != 0:
            raise PneuError(f"pneu bag record exited with code {recorder.returncode}; see {logs / 'bag.log'}")
    return {"commands": commands, "surfaces": surfaces, "pin_changes": len(read_pin_log(pin_log))}


def stop_recorder(recorder: subprocess.Popen[bytes]) -> None:
    """SIGINT, then SIGTERM if it is still running 20 s later (a signal is lost only if it comes
    while Python itself starts, before `pneu` can hold it back), then SIGKILL 10 s after that."""
    for number, patience_s in ((signal.SIGINT, 20.0), (signal.SIGTERM, 10.0)):
        recorder.send_signal(number)
        try:
            recorder.wait(patience_s)
            return
        except subprocess.TimeoutExpired:
            continue
    recorder.kill()
    recorder.wait()


def draw_bag_poses(bag: Path, bundle_dir: Path, directory: Path) -> list[Path]:
    """One picture per commanded pose in the bag, from the last surface predicted for it, coloured
    by its distance to the target that was commanded (not merely the nearest one)."""
    import numpy as np

    from ..bags import deserialize, read_bag
    from ..optimize.bundle import load_design_bundle
    from ..optimize.pictures import PosePicture, draw_poses

    bundle = load_design_bundle(bundle_dir)
    rest = bundle.mesh.vertices[: bundle.n_outer]

    def key(pressures: Any) -> tuple[float, ...]:
        return tuple(np.round(np.asarray(pressures, dtype=float), 1))

    commanded: dict[tuple[float, ...], int] = {}
    last: dict[tuple[float, ...], Any] = {}
    for message in read_bag(bag, ["/pneu/chamber_pressures", "/pneu/predicted_surface"]):
        decoded = deserialize(message)
        if message.topic == "/pneu/chamber_pressures":
            commanded.setdefault(key(decoded.pressures), int(decoded.target_index))
        else:
            last[key(decoded.chamber_pressures)] = decoded
    poses = []
    for pressures, surface in last.items():
        vertices = np.array([(p.x, p.y, p.z) for p in surface.mesh.vertices])
        index = commanded.get(pressures, -1 if not any(pressures) else surface.nearest_target)
        at_rest = index < 0
        name = "rest" if at_rest else bundle.target_names[index]
        kpa = ", ".join(f"{p / 1e3:.1f}" for p in pressures)
        title = f"{name}: predicted at [{kpa}] kPa"
        if not at_rest:
            title += (f", Hausdorff {surface.mismatch:.2e}" if surface.nearest_target == index
                      else f", closer to {bundle.target_names[surface.nearest_target]}")
        poses.append(PosePicture(title, vertices, bundle.outer_faces, rest if at_rest else bundle.targets[index]))
    return draw_poses(poses, directory, rest_vertices=rest)
