"""The node graph's reference tables, generated from the nodes themselves so that they cannot drift.

Each node is built in this process (no bundle, no port: nothing is loaded or opened), and its
publishers, subscriptions, services, action servers and declared parameters are read back with
their QoS, types, defaults, ranges and descriptions. ``scripts/ros_graph_reference.py`` writes
the tables into README.md (topics with QoS) and docs/ros_graph.md (everything), and
tests/nodes/test_reference.py fails when either is out of date.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
from typing import Any

import rclpy
import rclpy.action
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.qos import QoSProfile

from . import topics

# Entities every rclpy node or lifecycle node has; the tables list only the graph's own.
_STANDARD_TOPICS = {"/parameter_events", "/rosout"}
_STANDARD_SERVICE_SUFFIXES = ("describe_parameters", "get_parameters", "get_parameter_types", "list_parameters",
                              "set_parameters", "set_parameters_atomically", "get_type_description",
                              "change_state", "get_state", "get_available_states", "get_available_transitions",
                              "get_transition_graph")
_STANDARD_PARAMETERS = {"use_sim_time", "start_type_description_service"}


@dataclasses.dataclass(frozen=True)
class Endpoint:
    """One topic endpoint, service or action of a node: its resolved name (no namespace), type and QoS."""

    node: str
    kind: str  # publishes, subscribes, service, client, action
    name: str
    type_name: str
    qos: str = ""


def describe_qos(profile: QoSProfile) -> str:
    """``reliable, transient local, keep last 1`` for a profile."""
    history = profile.history.name.lower().replace("_", " ")
    depth = f" {profile.depth}" if profile.history.name == "KEEP_LAST" else ""
    reliability = profile.reliability.name.lower().replace("_", " ")
    durability = profile.durability.name.lower().replace("_", " ")
    return f"{reliability}, {durability}, {history}{depth}"


def _type_name(cls: Any) -> str:
    module = cls.__module__.split(".")
    return f"{module[0]}/{module[1]}/{cls.__name__}" if len(module) > 1 else cls.__name__


@contextlib.contextmanager
def _recording_action_servers() -> Iterator[list[tuple[Node, Any, str]]]:
    """Action servers do not keep their name; record it as they are made."""
    made: list[tuple[Node, Any, str]] = []
    original = rclpy.action.ActionServer.__init__

    def init(self: Any, node: Node, action_type: Any, action_name: str, *args: Any, **kwargs: Any) -> None:
        made.append((node, action_type, action_name))
        original(self, node, action_type, action_name, *args, **kwargs)

    rclpy.action.ActionServer.__init__ = init  # type: ignore[method-assign]  # patched on purpose, restored below
    try:
        yield made
    finally:
        rclpy.action.ActionServer.__init__ = original  # type: ignore[method-assign]  # undoes the patch


def _endpoints(node: Node, actions: list[tuple[Node, Any, str]]) -> list[Endpoint]:
    name = node.get_name()
    out = []
    for publisher in node.publishers:
        if publisher.topic_name not in _STANDARD_TOPICS:
            out.append(Endpoint(name, "publishes", publisher.topic_name, _type_name(publisher.msg_type),
                                describe_qos(publisher.qos_profile)))
    for subscription in node.subscriptions:
        out.append(Endpoint(name, "subscribes", subscription.topic_name, _type_name(subscription.msg_type),
                            describe_qos(subscription.qos_profile)))
    for service in node.services:
        resolved = node.resolve_service_name(service.srv_name, only_expand=True)
        if not resolved.endswith(_STANDARD_SERVICE_SUFFIXES):
            out.append(Endpoint(name, "service", resolved, _type_name(service.srv_type)))
    for client in node.clients:
        out.append(Endpoint(name, "calls", node.resolve_service_name(client.srv_name, only_expand=True),
                            _type_name(client.srv_type)))
    for owner, action_type, action_name in actions:
        if owner is node:
            out.append(Endpoint(name, "action", node.resolve_service_name(action_name, only_expand=True),
                                _type_name(action_type)))
    return out


def _default(node: Node, parameter: str) -> str:
    value = node.get_parameter(parameter).value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f"'{value}'"
    return repr(value)


def _range(descriptor: ParameterDescriptor) -> str:
    for bounds in list(descriptor.floating_point_range) + list(descriptor.integer_range):
        return f"{bounds.from_value:g} … {bounds.to_value:g}"
    return ""


_TYPE_NAMES = {ParameterType.PARAMETER_BOOL: "bool", ParameterType.PARAMETER_INTEGER: "integer",
               ParameterType.PARAMETER_DOUBLE: "double", ParameterType.PARAMETER_STRING: "string"}


def _parameter_rows(node: Node) -> list[list[str]]:
    names = [n for n in node.list_parameters([], 0).names if n not in _STANDARD_PARAMETERS]
    rows = []
    for descriptor in node.describe_parameters(names):
        rows.append([node.get_name(), f"`{descriptor.name}`", _TYPE_NAMES.get(descriptor.type, str(descriptor.type)),
                     f"`{_default(node, descriptor.name)}`", _range(descriptor),
                     "read-only" if descriptor.read_only else "when set",
                     descriptor.description.replace("|", "\\|")])
    return rows


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def _build_nodes() -> tuple[list[Node], list[tuple[Node, Any, str]]]:
    # Imported here: each module pulls in its stage of the core library.
    from .design_node import DesignNode
    from .pose_sequencer_node import PoseSequencerNode
    from .simulation_node import SimulationNode
    from .valve_driver_node import ValveDriverNode

    with _recording_action_servers() as actions:
        nodes: list[Node] = [cls() for cls in (DesignNode, SimulationNode, PoseSequencerNode, ValveDriverNode)]
    return nodes, actions


@dataclasses.dataclass(frozen=True)
class GraphReference:
    """The generated tables, as markdown."""

    topics: str  # every topic with its type, QoS and meaning (README's node-graph section)
    interfaces: str  # every topic, service, action and client per node
    parameters: str  # every parameter per node


def graph_reference() -> GraphReference:
    """Build the four nodes in a private context and tabulate them (needs only rclpy)."""
    context_owned = not rclpy.ok()
    if context_owned:
        rclpy.init(args=[])
    nodes: list[Node] = []
    try:
        nodes, actions = _build_nodes()
        endpoints = [e for node in nodes for e in _endpoints(node, actions)]
        by_topic: dict[str, dict[str, Any]] = {}
        for e in endpoints:
            if e.kind in ("publishes", "subscribes"):
                entry = by_topic.setdefault(e.name, {"type": e.type_name, "qos": set(), "publishers": [],
                                                     "subscribers": []})
                entry["qos"].add(e.qos)
                entry["publishers" if e.kind == "publishes" else "subscribers"].append(e.node)
        topic_rows = []
        for name in sorted(by_topic):
            entry = by_topic[name]
            topic_rows.append([f"`{name}`", entry["type"], "; ".join(sorted(entry["qos"])),
                               ", ".join(entry["publishers"]) or "(outside the graph)",
                               ", ".join(entry["subscribers"]) or "(outside the graph)",
                               topics.DESCRIPTIONS.get(name.lstrip("/"), topics.DESCRIPTIONS.get(name, ""))])
        interface_rows = [[e.node, e.kind, f"`{e.name}`", e.type_name, e.qos] for e in endpoints]
        parameter_rows = [row for node in nodes for row in _parameter_rows(node)]
        return GraphReference(
            topics=_table(["topic", "type", "QoS", "published by", "subscribed by", "what"], topic_rows),
            interfaces=_table(["node", "kind", "name", "type", "QoS"], interface_rows),
            parameters=_table(["node", "parameter", "type", "default", "range", "changes", "what"], parameter_rows))
    finally:
        for node in nodes:
            node.destroy_node()
        if context_owned:
            rclpy.try_shutdown()


README_BEGIN = "<!-- BEGIN generated by scripts/ros_graph_reference.py: topics -->"
README_END = "<!-- END generated: topics -->"

ROS_GRAPH_PAGE = """# The ROS 2 node graph: every topic, service, action and parameter

Generated from the nodes by `scripts/ros_graph_reference.py`; do not edit by hand (the tests
fail when this page and the nodes disagree). Names are shown without a namespace: with
`pneu graph --namespace rig_a` or `ros2 launch ... namespace:=rig_a` every name below except
`/diagnostics` and `/clock` moves under `/rig_a`.

Parameters marked read-only are read once, when the node starts; `ros2 param set` refuses them.
The others take effect when set: at the next message, request or design, or, for the valve
driver's link and limits, at the next configure (they are refused while the driver is
configured, with the reason).

Created at configure, so not listed below: the valve driver's `pneu/sensed_pressure/<chamber>`
(sensor_msgs/FluidPressure, absolute pressure = gauge + `atmospheric_pressure`), one per
chamber that has a pressure sensor.

## Topics

{topics}

## Every endpoint, by node

{interfaces}

## Parameters

{parameters}
"""


def generated_files(root: Any) -> dict[Any, str]:
    """The text README.md and docs/ros_graph.md under ``root`` (a Path) should have."""
    reference = graph_reference()
    readme_path = root / "README.md"
    readme = readme_path.read_text()
    begin, end = readme.index(README_BEGIN), readme.index(README_END)
    readme = readme[:begin] + README_BEGIN + "\n" + reference.topics + "\n" + readme[end:]
    page = ROS_GRAPH_PAGE.format(topics=reference.topics, interfaces=reference.interfaces,
                                 parameters=reference.parameters)
    return {readme_path: readme, root / "docs" / "ros_graph.md": page}
