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
    stale = []
    for path, text in generated_files(ROOT).items():
        if not path.is_file() or path.read_text() != text:
            stale.append(path)
            if "--check" not in argv:
                path.write_text(text)
    for path in stale:
        print(f"{'out of date' if '--check' in argv else 'written'}: {path.relative_to(ROOT)}")
    return 1 if stale and "--check" in argv else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
