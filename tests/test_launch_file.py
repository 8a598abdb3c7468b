"""The launch file (for full ROS 2 installs, where ros2launch exists) and `pneu graph` start the
same nodes with the same parameter file. ros2launch is not installable here, so the launch
file is checked by reading its syntax tree."""

import ast
from pathlib import Path

from pneu_ros.config import config_path, load_yaml
from pneu_ros.graph import NODES, parameter_sections

LAUNCH = Path(__file__).resolve().parents[1] / "launch" / "pneu_graph.launch.py"


def _calls(tree: ast.AST, *names: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") in names]


def _node_calls(tree: ast.AST) -> list[ast.Call]:
    return _calls(tree, "Node", "LifecycleNode")


def test_launch_file_starts_every_node_with_the_graph_parameters() -> None:
    tree = ast.parse(LAUNCH.read_text())
    calls = _node_calls(tree)
    executables = {}
    for call in calls:
        keywords = {k.arg: k.value for k in call.keywords}
        executables[keywords["executable"].value] = call
        assert keywords["package"].value == "pneu_ros"
    assert sorted(executables) == sorted(NODES)
    valve_driver_callee = executables["valve_driver_node"].func
    assert isinstance(valve_driver_callee, ast.Name) and valve_driver_callee.id == "LifecycleNode"
    declared = parameter_sections(load_yaml(config_path("graph.yaml")), config_path("graph.yaml"))
    for name, call in executables.items():
        parameters = {k.arg: k.value for k in call.keywords}["parameters"]
        # The parameter file comes first, so that the launch arguments' values override it.
        assert getattr(parameters.elts[0], "id", None) == "params_file", name
        overrides = [element for element in parameters.elts if isinstance(element, ast.Dict)]
        for override in overrides:
            for key in override.keys:
                assert key.value in declared[name], (name, key.value)


def _assigned(tree: ast.AST) -> dict[str, ast.expr]:
    return {target.id: node.value for node in ast.walk(tree) if isinstance(node, ast.Assign)
            for target in node.targets if isinstance(target, ast.Name)}


def test_launch_file_takes_a_namespace_a_parameter_file_sim_time_and_a_log_level() -> None:
    tree = ast.parse(LAUNCH.read_text())
    arguments = {}
    for call in _calls(tree, "DeclareLaunchArgument"):
        keywords = {k.arg: k.value for k in call.keywords}
        arguments[call.args[0].value] = keywords
    assert {"bundle", "port", "sequence", "namespace", "params_file", "use_sim_time", "log_level"} <= set(arguments)
    assert arguments["namespace"]["default_value"].value == ""
    assert arguments["use_sim_time"]["default_value"].value == "false"
    assert arguments["log_level"]["default_value"].value == "info"
    # The default parameter file is the package's config/graph.yaml.
    assert "graph.yaml" in ast.unparse(arguments["params_file"]["default_value"])
    assigned = _assigned(tree)
    for name in ("namespace", "params_file"):
        assert ast.unparse(assigned[name]) == f"LaunchConfiguration('{name}')"
    # use_sim_time reaches the nodes as a bool, not as the string "false".
    assert "value_type=bool" in ast.unparse(assigned["use_sim_time"])
    assert "LaunchConfiguration('log_level')" in ast.unparse(assigned["log_level"])
    for call in _node_calls(tree):
        keywords = {k.arg: k.value for k in call.keywords}
        assert getattr(keywords["namespace"], "id", None) == "namespace"
        assert getattr(keywords["ros_arguments"], "id", None) == "log_level"
        assert "use_sim_time" in [getattr(e, "id", None) for e in keywords["parameters"].elts]


def test_graph_parameter_file_applies_in_any_namespace() -> None:
    # rcl matches a section keyed by the bare node name only outside a namespace: a rig
    # launched with namespace:=rig_a would start on the nodes' defaults without the wildcard.
    data = load_yaml(config_path("graph.yaml"))
    assert sorted(data) == sorted(f"/**/{node}" for node in NODES)


# The transition events a lifecycle node publishes, as (start_state, goal_state) labels, for
# each request (ROS 2 lifecycle design: a primary state, the transition state, the next one).
LIFECYCLE_EVENTS = {
    "configure": [("unconfigured", "configuring"), ("configuring", "inactive")],
    "activate": [("inactive", "activating"), ("activating", "active")],
    "deactivate": [("active", "deactivating"), ("deactivating", "inactive")],  # ~/estop does this
}
TRANSITION_REQUEST = {"TRANSITION_CONFIGURE": "configure", "TRANSITION_ACTIVATE": "activate"}


def _handler_states(tree: ast.AST) -> tuple[str | None, str | None, list[str]]:
    """The OnStateTransition's start_state, goal_state and the transitions it emits."""
    (handler,) = _calls(tree, "OnStateTransition")
    keywords = {k.arg: k.value for k in handler.keywords}
    start = getattr(keywords.get("start_state"), "value", None)
    goal = getattr(keywords.get("goal_state"), "value", None)
    emitted = [k.value.attr for call in _calls(keywords["entities"], "ChangeState")
               for k in call.keywords if k.arg == "transition_id"]
    return start, goal, emitted


def _run_lifecycle(tree: ast.AST, requests: list[str]) -> str:
    """The driver's final state after the launch file's start-up and then ``requests``.

    The handler fires as launch_ros's OnStateTransition does: on every transition event whose
    start and goal labels equal the handler's (a state it leaves unset matches anything).
    """
    start, goal, emitted = _handler_states(tree)
    state = "unconfigured"
    fired = 0

    def run(request: str) -> None:
        # The handler's transitions run before the next request arrives (a user's request
        # comes after start-up has settled).
        nonlocal state, fired
        for event_start, event_goal in LIFECYCLE_EVENTS[request]:
            state = event_goal
            if (start is None or start == event_start) and (goal is None or goal == event_goal):
                fired += 1
                assert fired < 10, "the handler re-triggers itself"
                for transition in emitted:
                    run(TRANSITION_REQUEST[transition])

    for request in [TRANSITION_REQUEST[t] for t in _startup_transitions(tree)] + list(requests):
        run(request)
    return state


def _startup_transitions(tree: ast.AST) -> list[str]:
    (handler,) = _calls(tree, "OnStateTransition")
    inside = {id(n) for n in ast.walk(handler)}
    return [k.value.attr for call in _calls(tree, "ChangeState") if id(call) not in inside
            for k in call.keywords if k.arg == "transition_id"]


def test_launch_file_configures_then_activates_the_valve_driver() -> None:
    tree = ast.parse(LAUNCH.read_text())
    assert _startup_transitions(tree) == ["TRANSITION_CONFIGURE"]
    assert _handler_states(tree) == ("configuring", "inactive", ["TRANSITION_ACTIVATE"])
    assert _run_lifecycle(tree, []) == "active"


def test_an_e_stopped_valve_driver_stays_inactive() -> None:
    # ~/estop and an external deactivate both pass deactivating -> inactive; the launch file
    # must not answer that with ACTIVATE (it did while its handler named the goal state only).
    tree = ast.parse(LAUNCH.read_text())
    assert _run_lifecycle(tree, ["deactivate"]) == "inactive"
    assert _run_lifecycle(tree, ["deactivate", "activate", "deactivate"]) == "inactive"


def test_the_lifecycle_check_catches_a_handler_without_a_start_state() -> None:
    # The same logic on the old handler (goal state only) re-activates after an e-stop.
    old = LAUNCH.read_text().replace('start_state="configuring", ', "")
    assert _run_lifecycle(ast.parse(old), ["deactivate"]) == "active"
