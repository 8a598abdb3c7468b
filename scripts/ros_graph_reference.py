#!/usr/bin/env python3
"""Write the node graph's generated tables: README.md's topic table (with QoS) and
docs/ros_graph.md (every topic, service, action and parameter of every node).

Run it after changing a node's topics, services or parameters:
``.venv/bin/python scripts/ros_graph_reference.py``; tests/nodes/test_reference.py fails while
the files are out of date. ``--check`` only reports whether they are.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# After the sys.path line above, so that the checkout's package is the one imported.
from pneu_ros.nodes.reference import generated_files  # noqa: E402


def main(argv: list[str]) -> int:
    from generated import write_or_check  # scripts/, this script's folder

    return write_or_check(generated_files(ROOT), ROOT, argv)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
