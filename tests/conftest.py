"""Project-wide test configuration.

In CI (``CI`` set) a skipped test is a failure: CI installs everything, so nothing may skip.
DDS discovery is kept on the loopback for every test, and each pytest-xdist worker (``make test``
runs one per core) has ROS domains of its own (tests/ros_domains.py), so that two workers' graphs
never meet.
"""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]):  # type: ignore[no-untyped-def]
    outcome = yield
    report = outcome.get_result()
    if os.environ.get("CI") and report.skipped:
        report.outcome = "failed"
        report.longrepr = f"skipped in CI, which counts as a failure: {report.longrepr}"
