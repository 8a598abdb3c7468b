"""The node graph as plain processes, for machines without ros2launch (``pneu graph``).

Each node runs from its console script with ``--ros-args --params-file config/graph.yaml``
and per-node overrides, so the graph here and the launch file read the same parameters. No
rclpy import: this only starts, watches and stops processes.
"""

from __future__ import annotations

import dataclasses
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .config import config_path, load_yaml
from .errors import InputError, PneuError
from .processes import die_with_parent

NODES = ("design_node", "simulation_node", "pose_sequencer_node", "valve_driver_node")

#: A node writes the stacks of all its threads to its log on this signal (nodes/runner.py), and
#: a crash (SIGABRT, SIGSEGV) writes them too: :meth:`GraphProcesses.stop` sends it to a node that
#: does not stop in time before killing it, so that its log says where it hung.
STACK_DUMP_SIGNAL = signal.SIGUSR1
# How long a hung node has to write its stacks before it is killed.
STACK_DUMP_WAIT_S = 1.0
# How many of a failed node's last log lines `pneu graph` prints.
LOG_TAIL_LINES = 12

# A ROS 2 namespace: tokens of letters, digits and underscores, not starting with a digit,
# separated by "/" (rcl's validation rules, without importing rclpy here).
_NAMESPACE = re.compile(r"/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


def parameter_sections(data: Mapping[str, Any], path: Path) -> dict[str, dict[str, Any]]:
    """Each node's ``ros__parameters`` in a parameter file, keyed by the node's name.

    A section may be keyed ``design_node``, ``/design_node`` or ``/**/design_node``. The shipped
    file uses the wildcard form, which rcl matches in any namespace: a bare name matches only
    the node outside a namespace, so a namespaced rig would silently start on the defaults.
    """
    sections: dict[str, dict[str, Any]] = {}
    for key, section in data.items():
        node = str(key).removeprefix("/**/").removeprefix("/")
        if node not in NODES or not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise InputError(f"{path}: {key!r} is not a node section with ros__parameters "
                             f"(the nodes are {', '.join(NODES)})")
        if node in sections:
            raise InputError(f"{path}: {node} has more than one section")
        sections[node] = section["ros__parameters"]
    return sections


def normalized_namespace(namespace: str) -> str:
    """``rig_a`` or ``/rig_a`` as ``/rig_a``; "" for none; InputError for a name ROS 2 refuses."""
    if not namespace:
        return ""
    if not _NAMESPACE.fullmatch(namespace):
        raise InputError(f"--namespace {namespace!r}: not a ROS 2 namespace (letters, digits and underscores "
                         "separated by '/', no token starting with a digit)")
    return "/" + namespace.lstrip("/")


def ros_value(value: Any) -> str:
    """A parameter value as ``-p name:=value`` wants it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


@dataclasses.dataclass(frozen=True)
class GraphSpec:
    """Which nodes to start, the parameter file, per-node parameter overrides and the namespace
    ("" or an absolute one such as ``/rig_a``) that holds the graph's topics and services."""

    params_file: Path
    overrides: Mapping[str, Mapping[str, Any]] = dataclasses.field(default_factory=dict)
    nodes: tuple[str, ...] = NODES
    namespace: str = ""

    @classmethod
    def from_file(cls, params_file: str | os.PathLike[str] | None = None,
                  overrides: Mapping[str, Mapping[str, Any]] | None = None,
                  nodes: tuple[str, ...] = NODES, namespace: str = "") -> GraphSpec:
        path = Path(params_file) if params_file else config_path("graph.yaml")
        sections = parameter_sections(load_yaml(path), path)
        for node in nodes:
            if node not in NODES:
                raise InputError(f"graph: unknown node {node!r}; the nodes are {', '.join(NODES)}")
        for node, params in (overrides or {}).items():
            declared = sections.get(node, {})
            unknown = sorted(set(params) - set(declared) - {"use_sim_time"})  # every node has it
            if unknown:
                raise InputError(f"{path}: {node} has no parameter {', '.join(unknown)}")
        return cls(params_file=path, overrides=dict(overrides or {}), nodes=nodes,
                   namespace=normalized_namespace(namespace))

    def parameter(self, node: str, name: str) -> Any:
        """The value ``node`` starts with for parameter ``name``: the override, else the file's."""
        if name in self.overrides.get(node, {}):
            return self.overrides[node][name]
        return parameter_sections(load_yaml(self.params_file), self.params_file).get(node, {}).get(name)

    def command(self, node: str) -> list[str]:
        """The command line that starts ``node``."""
        executable = Path(sys.executable).parent / node
        args = [str(executable), "--ros-args", "--params-file", str(self.params_file)]
        if self.namespace:
            args += ["-r", f"__ns:={self.namespace}"]
        for name, value in self.overrides.get(node, {}).items():
            args += ["-p", f"{name}:={ros_value(value)}"]
        return args


def dump_stacks_and_kill(proc: subprocess.Popen[Any]) -> None:
    """Ask a hung node or `pneu graph` for the stacks of its threads (:data:`STACK_DUMP_SIGNAL`,
    written to its stderr), give it :data:`STACK_DUMP_WAIT_S` to write them, then kill it."""
    proc.send_signal(STACK_DUMP_SIGNAL)
    try:
        proc.wait(STACK_DUMP_WAIT_S)
    except subprocess.TimeoutExpired:
        proc.kill()


class GraphProcesses:
    """Starts the graph's node processes, watches them, and stops them with SIGINT."""

    def __init__(self, spec: GraphSpec, log_dir: str | os.PathLike[str], env: Mapping[str, str] | None = None) -> None:
        self.spec = spec
        self.log_dir = Path(log_dir)
        self.env = dict(env if env is not None else os.environ)
        self.processes: dict[str, subprocess.Popen[bytes]] = {}

    def start(self) -> GraphProcesses:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for node in self.spec.nodes:
            log = (self.log_dir / f"{node}.log").open("wb")
            # A session of its own: a terminal's Ctrl-C reaches only us, and stop() then sends each
            # node exactly one SIGINT (a second one would interrupt the valve driver's exit vent).
            self.processes[node] = subprocess.Popen(self.spec.command(node), env=self.env, stdout=log,
                                                    stderr=subprocess.STDOUT, start_new_session=True,
                                                    preexec_fn=die_with_parent(signal.SIGINT))
        return self

    def check(self) -> None:
        """Raise if a node has exited; its log's last line says why."""
        for node, proc in self.processes.items():
            if proc.poll() is not None:
                lines = self.log_tail(node, 1)
                raise PneuError(f"{node} exited with code {proc.returncode}: {lines[-1] if lines else 'no output'}")

    def stop(self, timeout: float = 10.0) -> dict[str, int]:
        """SIGINT every node (the valve driver vents on the way out), then wait; kill stragglers."""
        for proc in self.processes.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        codes = {}
        for node, proc in self.processes.items():
            try:
                codes[node] = proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                dump_stacks_and_kill(proc)
                codes[node] = proc.wait()
        return codes

    def log_tail(self, node: str, lines: int = LOG_TAIL_LINES) -> list[str]:
        """The last ``lines`` lines of ``node``'s log (empty if it has none)."""
        try:
            text = (self.log_dir / f"{node}.log").read_text(errors="replace")
        except OSError:
            return []
        return text.rstrip().splitlines()[-lines:]

    def __enter__(self) -> GraphProcesses:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
