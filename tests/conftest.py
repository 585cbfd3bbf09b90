"""Shared fixtures: the reference configuration and short runs reused across test modules."""

from __future__ import annotations

import functools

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
#: in-process tests beside them, in the time the first lane spends waiting on real time. (Both at the
#: same priority: at nice 10, under load 8 the in-process lane got a hundredth of the machine.)
REALTIME_LANE, INPROCESS_LANE = "realtime", "inprocess"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        lane = REALTIME_LANE if item.get_closest_marker("network") else INPROCESS_LANE
        item.add_marker(pytest.mark.xdist_group(lane))
