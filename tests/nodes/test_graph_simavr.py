"""The node graph against the real firmware in simavr: the valve pins follow the sequence.

pose_sequencer_node → valve_driver_node → the firmware on a pty; the firmware's pin log,
on the simulated clock, is the ground truth. The sequencer runs on that clock too (/clock from
the simulator, ``use_sim_time``): on a loaded machine simulated time falls behind the wall
clock, and holds timed on the wall would shrink on the firmware's clock.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import time

import pytest
from std_msgs.msg import String
from std_srvs.srv import Trigger

from pneu_msgs.msg import Design, ValveCommand
from pneu_ros.actuate.client import ValveArrayClient
from pneu_ros.actuate.driver import load_volume_curves
from pneu_ros.actuate.hardware import load_calibration, load_hardware_config
from pneu_ros.actuate.model import InflationModel, integrate_pressure
from pneu_ros.actuate.simulator import FirmwareSimulator, build_firmware, open_intervals
from pneu_ros.actuate.transport import SerialTransport
from pneu_ros.nodes.graph_client import GraphClient
from pneu_ros.nodes import qos, topics

from test_valve_driver_node import write_curves

PRESSURES = [[20e3, 0.0], [5e3, 30e3]]  # Pa gauge, targets a and b, chambers 0 and 1


@pytest.fixture(scope="module")
def firmware():
    return build_firmware()


@pytest.fixture
def simulator(firmware, tmp_path):
    sim = FirmwareSimulator(pin_log=tmp_path / "pins.csv", build=False).start()
    try:
        yield sim
    finally:
        sim.cleanup()


@pytest.fixture
def firmware_clock(ros, simulator):
    """/clock from the simulator's clock, as `pneu graph --sim` publishes it."""
    clock = GraphClient("firmware_clock", domain_id=ros.domain_id, listen=False)
    clock.publish_clock(lambda: simulator.sim_time_ms() / 1000.0)
    try:
        yield clock
    finally:
        clock.close()


def start_graph(ros, simulator, curves, script):
    driver = ros.start("valve_driver_node", parameters={"port": simulator.pty_path, "autostart": True,
                                                        "volume_curves": curves})
    sequencer = ros.start("pose_sequencer_node", parameters={"use_sim_time": True})
    node = ros.node("graph_test")
    design_pub = node.create_publisher(Design, topics.DESIGN, qos.LATCHED)
    design_pub.publish(Design(chamber_names=["chamber_0", "chamber_1"], target_names=["a", "b"],
                              pressures=[p for row in PRESSURES for p in row]))
    commands: list[ValveCommand] = []
    node.create_subscription(ValveCommand, topics.VALVE_COMMANDS, commands.append, qos.COMMANDS)
    script_pub = node.create_publisher(String, "/pose_sequencer_node/script", qos.COMMANDS)
    assert ros.spin_until(lambda: script_pub.get_subscription_count() > 0 and "ready:" in ros.log_of(driver),
                          timeout=30), ros.log_of(driver)
    script_pub.publish(String(data=json.dumps(script)))
    assert ros.call(node.create_client(Trigger, "/pose_sequencer_node/start"), Trigger.Request()).success
    return driver, sequencer, node, commands


def test_valve_pins_follow_the_sequence_pressures(ros, simulator, firmware_clock, tmp_path):
    curves_path = write_curves(tmp_path / "curves.json", 2)
    # Each rest is held past the 1.5 s full vent, so every command is one valve opening.
    script = {"steps": [{"target": "a", "hold": 0.7}, {"target": "b", "hold": 0.7}, {"target": "rest", "hold": 1.8},
                        {"target": "a", "hold": 0.7}, {"target": "rest", "hold": 0.2}]}
    n = len(script["steps"])
    driver, sequencer, node, commands = start_graph(ros, simulator, curves_path, script)
    # The holds run on the firmware's clock, which falls behind the wall on a loaded machine.
    assert ros.spin_until(lambda: len(commands) >= n, timeout=120), (len(commands), ros.log_of(driver),
                                                                      ros.log_of(sequencer))
    ros.spin_until(lambda: False, timeout=2.0)  # the full vent of the rest pose runs 1.5 s
    events = simulator.pin_events()
    calibration, curves = load_calibration(), load_volume_curves(curves_path)
    for chamber in (0, 1):
        inflate = open_intervals(events, f"c{chamber}_inflate")
        exhaust = open_intervals(events, f"c{chamber}_exhaust")
        # The boot vent opens every exhaust valve first; only pulses after it belong to the sequence.
        boot_end = exhaust[0][1] if exhaust and exhaust[0][0] < 1.0 else 0.0
        pulses = sorted([(a, b, "inflate") for a, b in inflate]
                        + [(a, b, "exhaust") for a, b in exhaust if a >= boot_end])
        commanded = [c for c in commands[:n] if c.actions[chamber] != ValveCommand.HOLD]
        assert len(pulses) == len(commanded), (chamber, pulses, commanded)
        pressure = 0.0
        for command, (start, end, kind) in zip(commanded, pulses, strict=True):
            action, duration = command.actions[chamber], command.durations[chamber]
            assert kind == ("inflate" if action == ValveCommand.INFLATE else "exhaust")
            if command.target_index < 0:
                # The rest pose vents: the exhaust stays open at least full_vent_ms, until the next pose.
                assert end - start >= duration * 1000.0 - 1.1
            else:
                assert abs((end - start) - duration * 1000.0) <= 1.1, (chamber, start, end, duration)
        # Replaying the pin timings through the plant model reaches each pose's pressure.
        pulse_iter = iter(pulses)
        for command in commands[:n]:
            if command.actions[chamber] == ValveCommand.HOLD:
                continue
            start, end, kind = next(pulse_iter)
            open_s = min(end - start, 5000.0) / 1000.0
            pressure = float(integrate_pressure(pressure, kind, open_s,
                                      curves[chamber], calibration))
            target = 0.0 if command.target_index < 0 else PRESSURES[command.target_index][chamber]
            if target == 0.0:
                assert pressure < 500.0
            else:
                assert pressure == pytest.approx(target, rel=0.03), (chamber, command.target_index)


def test_driver_restart_mid_sequence_vents_then_resumes(ros, simulator, firmware_clock, tmp_path):
    curves_path = write_curves(tmp_path / "curves.json", 2)
    script = {"loop": True, "steps": [{"target": "a", "hold": 0.5}, {"target": "b", "hold": 0.5}]}
    driver, sequencer, node, commands = start_graph(ros, simulator, curves_path, script)
    assert ros.spin_until(lambda: len(commands) >= 2, timeout=30), ros.log_of(driver)
    driver.send_signal(signal.SIGKILL)  # no chance to vent: the firmware's watchdog must
    driver.wait(10)
    killed_at = simulator.sim_time_ms()
    limits = load_hardware_config().limits
    heartbeat_ms = limits.heartbeat_ms
    # Wait on the firmware's clock, not the wall's: simulated time lags on a busy machine.
    simulator.wait_sim_time(killed_at + heartbeat_ms + 600)
    events = simulator.pin_events()
    calibration, curves = load_calibration(), load_volume_curves(curves_path)
    last_frame = max(t for t in simulator.rx_frame_times() if t <= killed_at + 50)
    # The interlocks may hold an exhaust valve shut up to min_off_ms after it last closed (and
    # switch_gap_ms after the chamber's inflation valve closed) when the watchdog trips.
    vented_by = last_frame + heartbeat_ms + max(limits.min_off_ms, limits.switch_gap_ms) + 1.1
    state = {}
    for event in events:
        if event.t_ms <= vented_by:
            state[event.pin] = event.value
    for chamber in range(8):
        assert state.get(f"c{chamber}_exhaust") == 1, (
            f"chamber {chamber} not venting {heartbeat_ms} ms after the link went quiet")
        assert state.get(f"c{chamber}_inflate", 0) == 0, f"chamber {chamber} still inflating"
    # Paused while the new driver connects: a target that arrives during its connect is applied
    # once it is connected, and the next step would cut that pulse short.
    assert ros.call(node.create_client(Trigger, "/pose_sequencer_node/pause"), Trigger.Request()).success
    before = len(commands)
    restarted = ros.start("valve_driver_node", parameters={"port": simulator.pty_path, "autostart": True,
                                                           "volume_curves": curves_path})
    assert ros.spin_until(lambda: "ready:" in ros.log_of(restarted), timeout=30), ros.log_of(restarted)
    assert ros.call(node.create_client(Trigger, "/pose_sequencer_node/resume"), Trigger.Request()).success
    assert ros.spin_until(lambda: len(commands) >= before + 2, timeout=30), ros.log_of(restarted)
    ros.spin_until(lambda: False, timeout=1.0)
    events = simulator.pin_events()
    # The restarted driver's HELLO is the first frame the board receives after the kill.
    hello_at = min(t for t in simulator.rx_frame_times() if t > killed_at + 50)
    # Vented from the watchdog trip until that HELLO: no valve moves in between.
    moved = [e for e in events if vented_by < e.t_ms <= hello_at]
    assert not moved, f"valves moved while the driver was down: {moved[:4]}"
    # The first pose after the restart starts from 0 Pa: its pulses have the durations the
    # model gives from 0 Pa, and the pins open for that long.
    model = InflationModel(curves, calibration, 2, max_pulse_ms=limits.max_pulse_ms,
                           full_vent_ms=limits.full_vent_ms)
    first = commands[before]
    assert first.target_index in (0, 1)
    inflating = [c for c in (0, 1) if first.actions[c] == ValveCommand.INFLATE]
    assert inflating, first
    for chamber in inflating:
        from_zero_ms = model.command_ms(chamber, 0.0, PRESSURES[first.target_index][chamber])[0]
        assert abs(first.durations[chamber] * 1000.0 - from_zero_ms) <= 1.1, (chamber, first.durations, from_zero_ms)
        opened = [(a, b) for a, b in open_intervals(events, f"c{chamber}_inflate") if a > hello_at]
        assert opened, f"chamber {chamber}: no inflation after the restart"
        assert abs((opened[0][1] - opened[0][0]) - from_zero_ms) <= 1.1, (chamber, opened[0], from_zero_ms)
    assert ros.stop(restarted) == 0


def test_configure_vents_a_board_that_still_holds_pressure(ros, simulator, tmp_path):
    """A board left pressurized by an earlier session (valves closed, pressure held, watchdog not
    yet tripped) is vented by the new driver right after its HELLO, before any pose target."""
    curves_path = write_curves(tmp_path / "curves.json", 2)
    earlier = ValveArrayClient(SerialTransport(simulator.pty_path, timeout=0.3, retries=3),
                               limits=dataclasses.replace(load_hardware_config().limits, heartbeat_ms=5000))
    earlier.connect()
    earlier.wait_vented(timeout_s=20.0)  # the boot vent holds off inflates until it has run full_vent_ms
    earlier.pulse(0, "inflate", 100)
    # Wait for the pulse to end on the firmware's clock, which lags the wall clock under load
    # (a fixed 0.3 s wall wait once read the clock 6 ms before the pulse ended).
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not any(
            end < float("inf") for _, end in open_intervals(simulator.pin_events(), "c0_inflate")):
        time.sleep(0.05)
    earlier.close()
    # The simulator's clock reading is updated every few ms and can trail the pin log's stamp of
    # the pulse's end (once 1621.46 against 1621.69 ms): the earlier session left at the later one.
    pulse_ends = [end for _, end in open_intervals(simulator.pin_events(), "c0_inflate") if end < float("inf")]
    left_at = max([simulator.sim_time_ms(), *pulse_ends])
    driver = ros.start("valve_driver_node", parameters={"port": simulator.pty_path, "autostart": True,
                                                        "volume_curves": curves_path})
    assert ros.spin_until(lambda: "connected:" in ros.log_of(driver), timeout=30), ros.log_of(driver)
    ros.spin_until(lambda: False, timeout=0.5)
    hello_at = min(t for t in simulator.rx_frame_times() if t > left_at)
    assert hello_at < left_at + 4500, "the driver started too late: the 5 s watchdog would vent by itself"
    events = simulator.pin_events()
    inflated = open_intervals(events, "c0_inflate")
    assert inflated and inflated[-1][1] <= left_at, "the earlier session's inflation did not happen"
    # Held (exhaust closed) from the inflation until the new driver's HELLO ...
    exhaust = [e for e in events if e.pin == "c0_exhaust" and inflated[-1][0] < e.t_ms <= hello_at]
    assert not any(e.value == 1 for e in exhaust), exhaust
    # ... and vented right after it, by configure, not by a pose target (there was none).
    opened = [e.t_ms for e in events if e.pin == "c0_exhaust" and e.value == 1 and e.t_ms > hello_at]
    assert opened and opened[0] < hello_at + 100.0, (hello_at, opened[:3])
    assert ros.stop(driver) == 0
