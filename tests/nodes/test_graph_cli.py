"""`pneu graph`: the four nodes as processes with config/graph.yaml's parameters."""

import signal
import subprocess

from conftest import VENV_BIN


def _stop(proc: subprocess.Popen, signum: int) -> str:
    """Send ``signum`` to a running `pneu graph` and return its output; if it hangs, fail with its
    output and the stacks of its threads, then kill it."""
    from pneu_ros.graph import dump_stacks_and_kill

    proc.send_signal(signum)
    try:
        return proc.communicate(timeout=60)[0]
    except subprocess.TimeoutExpired:
        dump_stacks_and_kill(proc)
        output = proc.communicate()[0]  # all of it: a communicate() after a timeout loses nothing
        raise AssertionError(f"pneu graph did not stop within 60 s of signal {signum}:\n{output}") from None


def test_exit_descriptions_name_the_signal():
    from pneu_ros.cli.graph import exit_description

    assert exit_description(0) == "code 0"
    assert exit_description(2) == "code 2"
    assert exit_description(-6) == "signal 6 (SIGABRT)"


def test_graph_starts_all_nodes_and_stops_them_cleanly(ros, tmp_path):
    logs = tmp_path / "logs"
    run = subprocess.run([str(VENV_BIN / "pneu"), "graph", "--port", "emulator://", "--duration", "6",
                          "--log-dir", str(logs)], env=ros.env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "stopped: design_node 0, simulation_node 0, pose_sequencer_node 0, valve_driver_node 0" in run.stdout
    for node in ("design_node", "simulation_node", "pose_sequencer_node", "valve_driver_node"):
        assert "Traceback" not in (logs / f"{node}.log").read_text()
    assert "connected: firmware" in (logs / "valve_driver_node.log").read_text()  # HELLO done on configure


def test_graph_stops_every_node_and_vents_on_sigterm(ros, tmp_path):
    logs = tmp_path / "logs"
    driver_log = logs / "valve_driver_node.log"
    proc = subprocess.Popen([str(VENV_BIN / "pneu"), "graph", "--port", "emulator://", "--log-dir", str(logs)],
                            env=ros.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    probe = ros.node("probe")
    nodes = {"design_node", "simulation_node", "pose_sequencer_node", "valve_driver_node"}
    try:
        # Every node up (a signal during a node's imports ends it before it can stop cleanly).
        assert ros.spin_until(lambda: nodes <= set(probe.get_node_names()) and driver_log.is_file()
                              and "connected: firmware" in driver_log.read_text(), timeout=60)
    finally:
        output = _stop(proc, signal.SIGTERM)
    assert "stopped: design_node 0, simulation_node 0, pose_sequencer_node 0, valve_driver_node 0" in output, output
    assert "exit: vented all chambers" in driver_log.read_text()


def test_graph_bad_bundle_is_one_line_exit_2(ros, tmp_path):
    run = subprocess.run([str(VENV_BIN / "pneu"), "graph", "--bundle", str(tmp_path / "nope"), "--log-dir",
                          str(tmp_path / "logs")], env=ros.env, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "--bundle" in run.stderr
    assert not (tmp_path / "logs").exists()


def _sequence_and_params(bundle_dir, tmp_path, hold: float, loop: bool = False):
    """A two-step sequence (the design's first target, then rest) and a graph.yaml whose tank is
    regulated above the design's pressures (the driver refuses a target above its supply)."""
    import json

    from pneu_ros.config import config_path
    from pneu_ros.optimize.bundle import load_design_bundle

    bundle = load_design_bundle(bundle_dir)
    sequence = tmp_path / "seq.yaml"
    sequence.write_text(json.dumps({"loop": loop, "steps": [{"target": bundle.target_names[0], "hold": hold},
                                                            {"target": "rest", "hold": hold}]}))
    params = tmp_path / "graph.yaml"
    params.write_text(config_path("graph.yaml").read_text().replace(
        "supply_pressure: 0.0", f"supply_pressure: {1.25 * float(bundle.pressures.max()):.1f}"))
    return sequence, params


def test_graph_plays_its_sequence_once_the_driver_is_ready(ros, bundle_dir, tmp_path):
    from pneu_msgs.msg import ValveCommand
    from pneu_ros.nodes import qos, topics

    sequence, params = _sequence_and_params(bundle_dir, tmp_path, 0.3)
    node = ros.node("listener")
    commands: list[ValveCommand] = []
    node.create_subscription(ValveCommand, topics.VALVE_COMMANDS, commands.append, qos.COMMANDS)
    proc = subprocess.Popen([str(VENV_BIN / "pneu"), "graph", "--params", str(params), "--bundle", str(bundle_dir),
                             "--port", "emulator://", "--sequence", str(sequence), "--log-dir", str(tmp_path / "logs")],
                            env=ros.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            # SIGINT ignored, as a background job of a non-interactive shell (CI)
                            # inherits it: the SIGINT below must stop the graph all the same.
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        # The sequence is not lost while the simulation node computes the V(p) curves.
        assert ros.spin_until(lambda: len(commands) >= 2, timeout=180)
        assert [c.target_index for c in commands[:2]] == [0, -1]
    finally:
        output = _stop(proc, signal.SIGINT)
    assert proc.returncode == 0, output
    assert "sequence started" in output


def test_graph_sim_times_the_sequence_on_the_firmware_clock(ros, bundle_dir, tmp_path):
    from pneu_msgs.msg import PoseTarget
    from pneu_ros.actuate.simulator import open_intervals, read_pin_log
    from pneu_ros.nodes import qos, topics

    sequence, _ = _sequence_and_params(bundle_dir, tmp_path, 0.4, loop=True)
    node = ros.node("listener")
    targets: list[PoseTarget] = []
    node.create_subscription(PoseTarget, topics.POSE_TARGET, targets.append, qos.COMMANDS)
    pins = tmp_path / "pins.csv"
    # No --params: with --sim the graph regulates the simulated tank above the design's pressures.
    proc = subprocess.Popen([str(VENV_BIN / "pneu"), "graph", "--bundle", str(bundle_dir),
                             "--sim", "--pin-log", str(pins), "--sequence", str(sequence),
                             "--log-dir", str(tmp_path / "logs")],
                            env=ros.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert ros.spin_until(lambda: len(targets) >= 3, timeout=180)
        ros.spin_until(lambda: False, timeout=1.0)
    finally:
        output = _stop(proc, signal.SIGINT)
    assert proc.returncode == 0, output
    # Stamped on the firmware's clock, which starts at its boot (the wall clock is ~1.8e9 s) ...
    stamps = [t.header.stamp.sec + t.header.stamp.nanosec * 1e-9 for t in targets[:3]]
    assert 0.0 < stamps[0] < 600.0, stamps
    # ... and the hold is timed on it: steps are due at multiples of the hold from the start, and
    # each is stamped at the poll that finds it due (every 5 ms, on a clock updated every 5 ms).
    # The second and third: the first is published by the start service, whose call can be late
    # on a loaded machine, and the schedule runs from the start.
    assert abs(stamps[2] - stamps[1] - 0.4) <= 0.03, stamps
    # The first target inflated: its pressure is above the calibration's 50 kPa supply, which the
    # driver would refuse.
    assert "simulated tank regulated at" in output
    assert open_intervals(read_pin_log(pins), "c0_inflate"), output


def test_graph_prints_how_a_failed_node_ended_and_the_end_of_its_log(monkeypatch, tmp_path, capsys):
    import argparse
    import faulthandler

    from pneu_ros import graph as graph_module
    from pneu_ros.graph import STACK_DUMP_SIGNAL
    from pneu_ros.cli import graph as graph_cli

    real_log_tail = graph_module.GraphProcesses.log_tail

    class AbortingSimulation:
        """GraphProcesses whose simulation node aborted on its way out."""

        def __init__(self, spec, log_dir, env=None):
            self.spec, self.log_dir = spec, tmp_path / "logs"

        def __enter__(self):
            self.log_dir.mkdir()
            (self.log_dir / "simulation_node.log").write_text("".join(f"line {k}\n" for k in range(30))
                                                              + "Fatal Python error: Aborted\n")
            return self

        def __exit__(self, *exc):
            return None

        def check(self):
            return None

        def stop(self):
            return {node: (-6 if node == "simulation_node" else 0) for node in self.spec.nodes}

        def log_tail(self, node):
            return real_log_tail(self, node)

    monkeypatch.setattr(graph_module, "GraphProcesses", AbortingSimulation)
    args = argparse.Namespace(params=None, bundle=None, port="emulator://", sim=False, pin_log=None, sequence=None,
                              duration=0.1, namespace="", log_dir=str(tmp_path / "logs"))
    try:
        assert graph_cli.run(args) == 1
    finally:
        faulthandler.unregister(STACK_DUMP_SIGNAL)
    out = capsys.readouterr().out
    assert "stopped: design_node 0, simulation_node -6, pose_sequencer_node 0, valve_driver_node 0" in out
    log = tmp_path / "logs" / "simulation_node.log"
    assert f"simulation_node exited with signal 6 (SIGABRT); the end of {log}:" in out
    assert "  | Fatal Python error: Aborted" in out and "  | line 19" in out and "line 18\n" not in out
