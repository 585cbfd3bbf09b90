"""Shared fixtures: the reference configuration and short runs reused across test modules."""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Iterator

import pytest

from bilateral import kernels
from bilateral.config import SimConfig
from bilateral.simulator import SimResult, simulate
from services import kernels_env
from services.testbed import stalls

# compiled kernels are cached where the teleop commands keep them (one folder per version of the
# source): a test process loads them instead of compiling the lock-step loop (~25 s) afresh
kernels.set_cache_dir(str(kernels_env.cache_dir()))
kernels_env.quiet()
# one BLAS thread in every test process and what it starts (the variable is inherited): a spinning
# OpenBLAS thread after each run's build takes the other lane's core, where the real-time lane's
# stations run (the simulation, transparency and coupling tests: 143.8 s -> 132.4 s, one run each)
kernels_env.one_blas_thread()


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
_START = pytest.StashKey["tuple[float, float] | None"]()
_BEGAN = pytest.StashKey[float]()
#: Started with the first real-time test of this process: when the machine as a whole stopped
#: (:mod:`services.testbed.stalls`), printed beside a failed real-time test.
_WATCH: list[stalls.StallWatch] = []


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        lane = REALTIME_LANE if item.get_closest_marker("network") else INPROCESS_LANE
        item.add_marker(pytest.mark.xdist_group(lane))


def _cpu_times() -> tuple[float, float] | None:
    """(steal, total) CPU seconds of this machine so far (/proc/stat), or None off Linux."""
    try:
        with open("/proc/stat", encoding="ascii") as f:
            ticks = [int(x) for x in f.readline().split()[1:]]
        hz = os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError):
        return None
    return ticks[7] / hz if len(ticks) > 7 else 0.0, sum(ticks[:8]) / hz


def _watch() -> stalls.StallWatch:
    if not _WATCH:
        _WATCH.append(stalls.StallWatch())
    return _WATCH[0]


@pytest.fixture
def machine() -> stalls.StallWatch:
    """The stall watch, for a real-time test whose claim is an unbroken link: the machine as a whole
    stopping long enough to trip one (``trips_allowed``) is the one trip it may see, and says so."""
    return _watch()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    """Remember the machine's CPU counters when a real-time test starts (see the report hook)."""
    if item.get_closest_marker("network"):
        _watch()
    item.stash[_START] = _cpu_times()
    item.stash[_BEGAN] = time.monotonic()
    yield


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    while _WATCH:
        _WATCH.pop().close()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    """A failed real-time test says how much of the machine the hypervisor took meanwhile (steal
    time: on a shared VM, a host that runs something else on our CPUs stalls every station at once,
    and a test that expects an unbroken link then fails for a reason outside the code), and when
    the machine stopped as a whole (a host's quota shows in no steal counter). Figures beside the
    failure, not an excuse: nothing is re-run or skipped."""
    outcome = yield
    report = outcome.get_result()
    start, now = item.stash.get(_START, None), _cpu_times()
    if report.failed and item.get_closest_marker("network") and start is not None and now is not None:
        steal, total = now[0] - start[0], now[1] - start[1]
        share = 100.0 * steal / total if total > 0 else 0.0
        report.sections.append(
            ("host", f"the hypervisor took {steal:.2f} s of this machine's CPU during this test ({share:.1f} %)")
        )
        if _WATCH:
            t0 = item.stash.get(_BEGAN, 0.0)
            report.sections.append(("machine", _WATCH[0].describe(t0, time.monotonic())))
