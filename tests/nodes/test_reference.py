"""The node graph's reference tables (README.md's topics, docs/ros_graph.md) are generated from
the nodes, and must be current (issue 19's done-when and issue 20.1)."""

from __future__ import annotations

from pathlib import Path

from pneu_ros.nodes.qos import COMMANDS, LATCHED
from pneu_ros.nodes.reference import describe_qos, generated_files, graph_reference

ROOT = Path(__file__).resolve().parents[2]


def test_generated_tables_are_current() -> None:
    stale = [str(path.relative_to(ROOT)) for path, text in generated_files(ROOT).items()
             if not path.is_file() or path.read_text() != text]
    assert not stale, f"out of date: {stale}; run .venv/bin/python scripts/ros_graph_reference.py"


def test_every_topic_has_its_qos_and_a_description() -> None:
    reference = graph_reference()
    rows = [line.split(" | ") for line in reference.topics.splitlines()[2:]]
    assert len(rows) >= 9
    for row in rows:
        assert row[2] and row[-1].strip(" |"), row
    design = next(row for row in rows if row[0] == "| `/pneu/design`")
    assert design[2] == describe_qos(LATCHED) == "reliable, transient local, keep last 1"
    assert describe_qos(COMMANDS) == "reliable, volatile, keep last 10000"
    assert "`bundle_path` | string | `''` |  | read-only" in reference.parameters
