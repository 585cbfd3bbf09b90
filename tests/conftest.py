"""Shared fixtures: the reference configuration and short runs reused across test modules."""

from __future__ import annotations

import functools
import os

import pytest

from bilateral.config import SimConfig
from bilateral.simulator import SimResult, simulate


@functools.cache
def run(scenario: str, controller: str = "fntsmc", observer: str = "afob", duration_s: float = 0.0) -> SimResult:
    """A cached lock-step run of the reference configuration (runs are deterministic)."""
    side = {"controller": controller, "observer": observer}
    cfg = SimConfig(scenario=scenario, duration_s=duration_s).replace(master=side, slave=side)
    return simulate(cfg)


#: The suite runs in two lanes (pyproject: ``-n 2 --dist loadgroup``): the tests that start real
#: processes over Zenoh, one at a time (their figures assume one rig on the machine), and the
#: in-process tests beside them at a lower CPU priority, so that they take what the real-time lane
#: leaves idle (it mostly waits on real time) and not what it needs.
REALTIME_LANE, INPROCESS_LANE = "realtime", "inprocess"
INPROCESS_NICE = 10


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        lane = REALTIME_LANE if item.get_closest_marker("network") else INPROCESS_LANE
        item.add_marker(pytest.mark.xdist_group(lane))


def pytest_runtest_setup(item: pytest.Item) -> None:
    if os.environ.get("PYTEST_XDIST_WORKER") and not item.get_closest_marker("network"):
        # (Linux: the calling thread's nice value, inherited by the threads and processes it starts)
        if os.getpriority(os.PRIO_PROCESS, 0) < INPROCESS_NICE:
            os.setpriority(os.PRIO_PROCESS, 0, INPROCESS_NICE)
