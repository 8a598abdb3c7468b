"""Every node starts from its console script, is seen on the graph, declares its parameters and
stops cleanly on SIGINT."""

from __future__ import annotations

import pytest
from rcl_interfaces.srv import ListParameters

EXPECTED_PARAMETERS = {
    "design_node": {"bundle_path"},
    "simulation_node": {"bundle_path"},
    "pose_sequencer_node": {"sequence_file", "autostart", "tick_period"},
    "valve_driver_node": {"port", "baud"},
}


@pytest.mark.parametrize("executable", sorted(EXPECTED_PARAMETERS))
def test_node_starts_declares_parameters_and_stops_on_sigint(ros, executable):
    proc = ros.start(executable)
    probe = ros.node("probe")
    assert ros.spin_until(lambda: executable in probe.get_node_names()), ros.log_of(proc)
    client = probe.create_client(ListParameters, f"/{executable}/list_parameters")
    names = set(ros.call(client, ListParameters.Request()).result.names)
    assert EXPECTED_PARAMETERS[executable] <= names, names
    assert ros.stop(proc) == 0, ros.log_of(proc)
    assert "Traceback" not in ros.log_of(proc)


@pytest.mark.parametrize("parameter, message", [("baud:=10", "out of range"), ("link_timeout:=1", "expecting type")])
def test_bad_parameter_is_one_line_exit_2(ros, parameter, message):
    proc = ros.start("valve_driver_node", "--ros-args", "-p", parameter)
    assert proc.wait(30) == 2
    log = ros.log_of(proc)
    assert message in log and "Traceback" not in log and log.strip().count("\n") == 0
