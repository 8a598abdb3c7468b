"""The launch file (for full ROS 2 installs, where ros2launch exists) and `pneu graph` start the
same nodes with the same parameter file. ros2launch is not installable here, so the launch
file is checked by reading its syntax tree."""

import ast
from pathlib import Path

from pneu_ros.config import config_path, load_yaml
from pneu_ros.graph import NODES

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
    assert getattr(executables["valve_driver_node"].func, "id") == "LifecycleNode"
    declared = load_yaml(config_path("graph.yaml"))
    for name, call in executables.items():
        parameters = {k.arg: k.value for k in call.keywords}["parameters"]
        overrides = [element for element in parameters.elts if isinstance(element, ast.Dict)]
        for override in overrides:
            for key in override.keys:
                assert key.value in declared[name]["ros__parameters"], (name, key.value)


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
