"""Run a scenario on running stations and report what a user would check (``python -m services.testbed.probe``).

Opens a tool session with the usual Zenoh options, starts ``free-space`` on both stations,
collects both sides' telemetry for ``--seconds``, and prints one JSON object: L2 of theta_m - theta_s
and theta_d - theta_s over the window, the master's median RTT, one-way sample age at the slave,
and both stations' status. Used by the multi-host tests and benchmark, run inside a network
namespace. Assumes master and slave share a monotonic clock (one machine), as namespaces do.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

import numpy as np

from bilateral import metrics
from protocol.client import ask
from services.zenoh_setup import add_zenoh_arguments, make_config, open_session

RAD2DEG = 180.0 / math.pi


def collect(session: Any, rig: str, seconds: float, scenario: str = "free-space") -> dict[str, Any]:
    from .rig import TelemetryLog, arm_linked, wait_linked

    wait_linked(session, rig, link_s=20.0)
    armed, line = arm_linked(session, rig)  # the stations start disarmed
    if not armed:
        raise SystemExit(f"probe: {line}")
    before = {side: ask(session, rig, side, "status").data for side in ("master", "slave")}
    log = TelemetryLog(session, rig)
    try:
        for side in ("slave", "master"):
            r = ask(session, rig, side, "scenario.start", {"name": scenario})
            if not r.ok:
                raise SystemExit(f"probe: {side} refused the scenario: {r.error}")
        time.sleep(seconds)
        m, s = log.series("master"), log.series("slave")
    finally:
        log.close()
    status = {side: ask(session, rig, side, "status").data for side in ("master", "slave")}
    for side in ("master", "slave"):
        ask(session, rig, side, "scenario.stop")
    sel = m["mono"] > m["mono"][-1] - seconds + 0.5
    # the slave's times on the master's clock: two hosts' clocks differ by the master's estimate
    offset = status["master"].get("clock_offset_s")
    th_s = metrics.on_grid(m["mono"][sel], s["mono"] - (offset if isinstance(offset, float) else 0.0), s["theta_rad"])
    err = metrics.tracking(m["theta_d_rad"][sel], m["theta_rad"][sel], th_s)
    rtt = m["rtt_s"][sel]
    return {
        "l2_ms_deg": err["l2_ms_deg"],
        "l2_ds_deg": err["l2_ds_deg"],
        "rtt_ms_p50": float(np.nanmedian(rtt) * 1e3),
        "rtt_ms_p99": float(np.nanpercentile(rtt, 99) * 1e3),
        "rows": int(sel.sum()),
        "seconds": seconds,
        # link losses during the measured scenario (not while routes were still forming at start-up)
        "link_trips": {side: status[side].get("link_trips", 0) - before[side].get("link_trips", 0) for side in status},
        # and the samples each door received and dropped during it (a loaded host's start-up may drop
        # a backlog as stale before the scenario: counted in the status, not here)
        "window": {side: _window(before[side], status[side]) for side in status},
        "status": status,
    }


def _window(before: dict[str, Any], after: dict[str, Any]) -> dict[str, Any]:
    drops0, drops1 = before.get("sample_drops", {}), after.get("sample_drops", {})
    return {
        "samples_received": after.get("samples_received", 0) - before.get("samples_received", 0),
        "sample_drops": {k: v - drops0.get(k, 0) for k, v in drops1.items() if v != drops0.get(k, 0)},
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="services.testbed.probe")
    p.add_argument("--seconds", type=float, default=6.0)
    add_zenoh_arguments(p)
    args = p.parse_args(argv)
    session = open_session(make_config(args, "tool"))
    try:
        print(json.dumps(collect(session, args.rig, args.seconds)))
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
