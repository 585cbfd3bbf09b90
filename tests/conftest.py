"""Shared fixtures: the reference configuration and short runs reused across test modules."""

from __future__ import annotations

import functools

from bilateral.config import SimConfig
from bilateral.simulator import SimResult, simulate


@functools.cache
def run(scenario: str, controller: str = "fntsmc", observer: str = "afob", duration_s: float = 0.0) -> SimResult:
    """A cached lock-step run of the reference configuration (runs are deterministic)."""
    side = {"controller": controller, "observer": observer}
    cfg = SimConfig(scenario=scenario, duration_s=duration_s).replace(master=side, slave=side)
    return simulate(cfg)
