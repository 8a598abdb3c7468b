"""ROS domains per pytest-xdist worker: ``make test`` runs one worker per core, and two workers'
graphs must never meet on one domain."""

from __future__ import annotations

import os

from pneu_ros.cli.demo import MAX_DOMAIN, MIN_DOMAIN


def worker_domains() -> range:
    """The ROS domain ids this pytest process may use: its share of the ids safe on Linux (all
    of them without xdist)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = max(int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1), 1)
    index = int(worker[2:]) % count if worker.startswith("gw") else 0
    span = (MAX_DOMAIN - MIN_DOMAIN + 1) // count
    first = MIN_DOMAIN + span * index
    return range(first, first + span)
