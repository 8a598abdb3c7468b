"""Make the committed bag fixtures of tests/fixtures/bags (run from the repo root).

- ``sequence``: a /pneu/design message (two chambers, three targets) and a stream of
  /pneu/pose_target messages, as pose_sequencer_node would publish them.
- ``golden_valve_commands``: the /pneu/valve_commands that valve_driver_node must send for
  that input, computed here by the core library (PoseDriver on the device emulator) with no
  ROS in the loop, so the test checks that the node graph reproduces the core's answer.
- ``volume_curves.json``: the chambers' V(p) curves both use.

Usage: .venv/bin/python scripts/make_bag_fixtures.py [OUT_DIR]
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
from pathlib import Path

import numpy as np

from pneu_ros.actuate.client import ValveArrayClient
from pneu_ros.actuate.driver import PoseDriver, PressureTable, load_volume_curves
from pneu_ros.actuate.hardware import load_calibration, load_hardware_config
from pneu_ros.actuate.model import InflationModel, synthetic_volume_curve
from pneu_ros.actuate.transport import EmulatorTransport, ManualClock
from pneu_ros.bags import BagWriter, project_typestore
from pneu_ros.nodes import qos
from pneu_ros.nodes.bag_nodes import bag_qos

CHAMBERS = ("chamber_0", "chamber_1")
TARGETS = ("bend_left", "bend_right", "expand")
PRESSURES = np.array([[24e3, 0.0], [0.0, 24e3], [18e3, 18e3]])  # Pa gauge, (targets, chambers)
SEQUENCE = [0, 1, 2, -1, 1, 0, 2, 2, -1, 0]  # target indices; -1 is rest
# 4.5 s between pose targets: the 1.5 s full vent (the longest pulse) plus 3 s of slack, so no
# command is cut short by the next one and the golden stream does not depend on delivery jitter (a
# cut-short pulse is credited for the time it ran, which varies from one playback to the next).
# The graph has delivered a target up to 1.6 s late and the next one on time, even on an idle
# machine; tests/nodes/test_bag_playback.py plays again when a target still came too soon.
STEP_NS = 4_500_000_000
START_NS = 1_000_000_000

FIXTURE_SUPPLY_PRESSURE = 50e3  # Pa gauge


def curves_document() -> dict:
    curves = [synthetic_volume_curve(rest_volume=v0, inflated_volume=v1) for v0, v1 in ((18e-6, 40e-6), (22e-6, 47e-6))]
    return {"curves": [{"chamber": name, "pressures": c.pressures.tolist(), "volumes": c.volumes.tolist()}
                       for name, c in zip(CHAMBERS, curves, strict=True)]}


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    curves_path = out / "volume_curves.json"
    curves_path.write_text(json.dumps(curves_document(), indent=1) + "\n")
    typestore = project_typestore()
    T = typestore.types

    def header(ns: int) -> object:
        stamp = T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id="")

    for name in ("sequence", "golden_valve_commands"):
        shutil.rmtree(out / name, ignore_errors=True)
    sequence = BagWriter(out / "sequence", "mcap")
    design = T["pneu_msgs/msg/Design"](header=header(START_NS), bundle_path="", chamber_names=list(CHAMBERS),
                                       target_names=list(TARGETS), pressures=PRESSURES.ravel(),
                                       hausdorff=np.zeros(len(TARGETS)))
    # Each topic with the QoS its node's publisher offers, as a recording of the graph holds it.
    sequence.write("/pneu/design", "pneu_msgs/msg/Design", START_NS,
                   typestore.serialize_cdr(design, "pneu_msgs/msg/Design"), [bag_qos(qos.LATCHED)])
    for step, index in enumerate(SEQUENCE):
        ns = START_NS + (step + 1) * STEP_NS
        pose = T["pneu_msgs/msg/PoseTarget"](header=header(ns), index=index,
                                             target_name="rest" if index < 0 else TARGETS[index],
                                             sequence_id=1, step=step, hold_s=STEP_NS * 1e-9)
        sequence.write("/pneu/pose_target", "pneu_msgs/msg/PoseTarget", ns,
                       typestore.serialize_cdr(pose, "pneu_msgs/msg/PoseTarget"), [bag_qos(qos.COMMANDS)])
    sequence.close()

    hardware = load_hardware_config()
    # The driver credits each pulse only for the time until the next target replaced it, so
    # the golden stream is computed on the bag's own timing: a fake clock advanced STEP_NS.
    clock = ManualClock()
    transport = EmulatorTransport(clock=clock)
    client = ValveArrayClient(transport, limits=hardware.limits)
    client.connect()
    # The emulated board vents at boot and refuses inflation until that has run, as the firmware does.
    clock.advance(hardware.limits.full_vent_ms / 1000.0)
    transport.advance()
    # The fixtures' rig: the shipped calibration with a 50 kPa tank (tests/nodes/test_bag_playback.py
    # runs the driver with the same supply_pressure).
    calibration = dataclasses.replace(load_calibration(), supply_pressure=FIXTURE_SUPPLY_PRESSURE)
    model = InflationModel(load_volume_curves(curves_path), calibration, len(CHAMBERS),
                           max_pulse_ms=hardware.limits.max_pulse_ms, full_vent_ms=hardware.limits.full_vent_ms)
    driver = PoseDriver(client, model, PressureTable(CHAMBERS, TARGETS, PRESSURES), clock=clock)
    golden = BagWriter(out / "golden_valve_commands", "mcap")
    actions = {"hold": 0, "inflate": 1, "exhaust": 2}
    for step, index in enumerate(SEQUENCE):
        sent = driver.go_to(index)
        ns = START_NS + (step + 1) * STEP_NS
        command = T["pneu_msgs/msg/ValveCommand"](
            header=header(ns), seq=sent.frame_seq or 0, target_index=index,
            chambers=np.array([p.chamber for p in sent.pulses], np.uint8),
            actions=np.array([actions[p.kind] for p in sent.pulses], np.uint8),
            durations=np.array([p.ms / 1000.0 for p in sent.pulses]))
        golden.write("/pneu/valve_commands", "pneu_msgs/msg/ValveCommand", ns,
                     typestore.serialize_cdr(command, "pneu_msgs/msg/ValveCommand"), [bag_qos(qos.COMMANDS)])
        clock.advance(STEP_NS * 1e-9)
        transport.advance()
    golden.close()
    client.close()
    print(f"wrote {out}/sequence, {out}/golden_valve_commands, {curves_path}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("tests/fixtures/bags"))
