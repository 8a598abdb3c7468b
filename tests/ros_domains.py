"""ROS domains per pytest-xdist worker: ``make test`` runs one worker per core, and two workers'
graphs must never meet on one domain."""

from __future__ import annotations

import os

# ROS domain ids safe on Linux are 1..101 (0 is everyone's default); the workers split them.
_FIRST_DOMAIN, _LAST_DOMAIN = 1, 100


def worker_domains() -> range:
    """The ROS domain ids this pytest process may use (all of them without xdist)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
    index = int(worker[2:]) if worker.startswith("gw") else 0
    span = (_LAST_DOMAIN - _FIRST_DOMAIN + 1) // max(count, 1)
    first = _FIRST_DOMAIN + span * (index % max(count, 1))
    return range(first, first + span)
