"""How the nodes declare their parameters: which take effect when set, and which cannot change.

Three kinds, so that ``ros2 param set`` never silently does nothing:
- read once, at start: declared ``read_only``; rcl refuses a change ("parameter is read only");
- read when used (per message, per request): change freely, it takes effect at the next use;
- read on a lifecycle transition (the valve driver's port and limits, read at configure):
  refused while they are in use, with the reason, by :func:`refuse_changes_while`.
Values are checked by the descriptor's ranges, and by :func:`check_values` where a range cannot
say it (a frame_id must not be empty).
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter


def float_range(low: float, high: float) -> list[FloatingPointRange]:
    """A descriptor's ``floating_point_range`` from ``low`` to ``high`` (inclusive)."""
    return [FloatingPointRange(from_value=low, to_value=high)]


def int_range(low: int, high: int) -> list[IntegerRange]:
    """A descriptor's ``integer_range`` from ``low`` to ``high`` (inclusive)."""
    return [IntegerRange(from_value=low, to_value=high)]


def read_only(description: str, **ranges: object) -> ParameterDescriptor:
    """The descriptor of a parameter the node reads once, when it starts."""
    return ParameterDescriptor(description=description, read_only=True, **ranges)


def refuse_changes_while(node: Node, names: Collection[str], in_use: Callable[[], bool], reason: str) -> None:
    """Refuse a change to any of ``names`` while ``in_use()`` holds, saying ``reason``."""
    watched = frozenset(names)

    def callback(parameters: list[Parameter]) -> SetParametersResult:
        changed = sorted(p.name for p in parameters if p.name in watched)
        if changed and in_use():
            return SetParametersResult(successful=False, reason=f"{', '.join(changed)}: {reason}")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(callback)


def check_values(node: Node, checks: Mapping[str, Callable[[object], str | None]]) -> None:
    """Refuse a value that ``checks[name](value)`` describes as wrong (it returns the reason)."""

    def callback(parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            check = checks.get(parameter.name)
            problem = check(parameter.value) if check is not None else None
            if problem:
                return SetParametersResult(successful=False, reason=f"{parameter.name}: {problem}")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(callback)


def non_empty(value: object) -> str | None:
    """A check for :func:`check_values`: the string must not be empty."""
    return "must not be empty" if not str(value).strip() else None
