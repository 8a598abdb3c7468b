"""Every node starts from its console script, is seen on the graph, declares its parameters and
stops cleanly on SIGINT."""

from __future__ import annotations

import pytest
from rcl_interfaces.srv import ListParameters

EXPECTED_PARAMETERS = {
    "design_node": {"bundle_path"},
    "simulation_node": {"bundle_path"},
    "pose_sequencer_node": {"sequence_file", "autostart", "tick_period"},
    "valve_driver_node": {"port", "baudrate"},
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


@pytest.mark.parametrize("parameter, message", [("baudrate:=-5", "out of range"), ("timeout_s:=1", "expecting type")])
def test_bad_parameter_is_one_line_exit_2(ros, parameter, message):
    proc = ros.start("valve_driver_node", "--ros-args", "-p", parameter)
    assert proc.wait(30) == 2
    log = ros.log_of(proc)
    assert message in log and "Traceback" not in log and log.strip().count("\n") == 0


def test_two_rigs_run_side_by_side_in_namespaces_with_the_graph_parameter_file(ros, tmp_path):
    # config/graph.yaml keys its sections /**/NODE, so a namespaced node still gets them: change
    # one value and read it back from both rigs.
    from rcl_interfaces.srv import GetParameters

    from pneu_ros.config import config_path

    params = tmp_path / "graph.yaml"
    text = config_path("graph.yaml").read_text()
    assert "tick_period: 0.05" in text
    params.write_text(text.replace("tick_period: 0.05", "tick_period: 0.07"))
    rigs = [ros.start("pose_sequencer_node", "--ros-args", "--params-file", str(params), "-r", f"__ns:=/{rig}")
            for rig in ("rig_a", "rig_b")]
    probe = ros.node("probe")

    def both_rigs_publish() -> bool:
        names = {name for name, _types in probe.get_topic_names_and_types()}
        return {"/rig_a/pneu/pose_target", "/rig_b/pneu/pose_target"} <= names

    assert ros.spin_until(both_rigs_publish, timeout=30.0), [ros.log_of(p) for p in rigs]
    assert "/pneu/pose_target" not in {name for name, _types in probe.get_topic_names_and_types()}
    for rig in ("rig_a", "rig_b"):
        client = probe.create_client(GetParameters, f"/{rig}/pose_sequencer_node/get_parameters")
        (value,) = ros.call(client, GetParameters.Request(names=["tick_period"])).values
        assert value.double_value == 0.07, rig
        services = {name for name, _types in probe.get_service_names_and_types()}
        assert f"/{rig}/pose_sequencer_node/start" in services
    for proc in rigs:
        assert ros.stop(proc) == 0, ros.log_of(proc)


def set_parameter(ros, setter, name: str, value: object):
    """Set one parameter through a node's ``set_parameters`` service; its SetParametersResult.
    rclpy's Parameter picks the message's type from ``value``."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    (result,) = ros.call(setter, request).results
    return result


def test_parameters_read_at_start_are_read_only_and_the_others_are_checked(ros):
    from rcl_interfaces.srv import GetParameters, SetParameters

    proc = ros.start("design_node")
    probe = ros.node("probe")
    setter = probe.create_client(SetParameters, "/design_node/set_parameters")
    getter = probe.create_client(GetParameters, "/design_node/get_parameters")

    refused = set_parameter(ros, setter, "bundle_path", "/elsewhere")
    assert not refused.successful and "read-only" in refused.reason.replace(" ", "-").lower(), refused.reason
    empty = set_parameter(ros, setter, "frame_id", "")
    assert not empty.successful and "frame_id: must not be empty" in empty.reason
    assert set_parameter(ros, setter, "frame_id", "rig_a_object").successful
    values = ros.call(getter, GetParameters.Request(names=["bundle_path", "frame_id"])).values
    assert [v.string_value for v in values] == ["", "rig_a_object"]
    assert ros.stop(proc) == 0, ros.log_of(proc)


def test_valve_driver_refuses_link_parameters_while_configured(ros):
    # Read at configure: accepted while unconfigured (they apply at the next configure), refused
    # with the reason while the link is in use; read-only ones are refused in every state.
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from rcl_interfaces.srv import SetParameters

    proc = ros.start("valve_driver_node", parameters={"port": "emulator://"})
    probe = ros.node("probe")
    setter = probe.create_client(SetParameters, "/valve_driver_node/set_parameters")
    change = probe.create_client(ChangeState, "/valve_driver_node/change_state")

    assert set_parameter(ros, setter, "retries", 4).successful  # unconfigured: takes effect at configure
    configure = ChangeState.Request()
    configure.transition.id = Transition.TRANSITION_CONFIGURE
    assert ros.call(change, configure, timeout=60.0).success, ros.log_of(proc)
    refused = set_parameter(ros, setter, "retries", 2)
    assert not refused.successful and refused.reason.startswith("retries: read at configure"), refused.reason
    autostart = set_parameter(ros, setter, "autostart", True)
    assert not autostart.successful and "read-only" in autostart.reason.replace(" ", "-").lower()
    cleanup = ChangeState.Request()
    cleanup.transition.id = Transition.TRANSITION_CLEANUP
    assert ros.call(change, cleanup, timeout=60.0).success, ros.log_of(proc)
    assert set_parameter(ros, setter, "retries", 2).successful
    assert ros.stop(proc) == 0, ros.log_of(proc)
