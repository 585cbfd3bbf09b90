"""Measures a fault from inside a host: ``python -m services.testbed.fault_probe --rig R --connect ...``.

Starts free space on both stations, prints ``READY`` and waits for one line on stdin,
``FAULT <t_start> <t_end>`` (monotonic seconds, shared by every namespace of the machine), then
keeps recording a few seconds and prints one JSON object about the station it watches: its
largest delta P and reference steps before the fault and after it, when its watchdog saw the
outage, and when the link was back.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from protocol.client import ask
from services.zenoh_setup import add_zenoh_arguments, make_config, open_session


def measure(
    series: dict[str, np.ndarray], t0: float, t1: float, window_s: float = 3.0, rows_may_be_missed: bool = False
) -> dict[str, Any]:
    """The figures of one fault from one station's telemetry (``mono`` on the machine's clock).

    A gap between rows is a stall of the station itself, and the change across it is a real step
    of what its valves see; unless ``rows_may_be_missed``: the watching session's own route was
    down (through a restarted router) while the station ran on, and a gap is rows it missed, so
    steps are judged between consecutive ticks only. ``rows_missing_s`` is the largest gap.
    """
    t = series["mono"]
    dp, ref, ok = np.abs(np.diff(series["delta_p_bar"])), np.abs(np.diff(series["ref_rad"])), series["link_ok"]
    gaps = np.diff(t)
    tick = gaps < 1.5 * float(np.median(gaps)) if rows_may_be_missed else np.ones(gaps.shape, dtype=bool)
    before = (t[1:] > t0 - window_s) & (t[1:] < t0) & tick
    after = (t[1:] >= t0) & (t[1:] < t1 + window_s) & tick
    lost = t[(t >= t0) & (ok == 0)]
    back = t[(t >= t1) & (ok == 1)]
    judged = (t[1:] >= t0) & (t[1:] < t1 + window_s)
    return {
        "rows_missing_s": float(np.max(gaps[judged], initial=0.0)) if judged.any() else 0.0,
        "rows_may_be_missed": rows_may_be_missed,
        "dp_step_before_bar": float(dp[before].max()),
        "dp_step_after_bar": float(dp[after].max()),
        "ref_step_before_deg": float(np.degrees(ref[before].max())),
        "ref_step_after_deg": float(np.degrees(ref[after].max())),
        "detect_s": float(lost[0] - t0) if lost.size else None,
        "relink_s": float(back[0] - t1) if back.size else None,
    }


def main() -> int:
    from services.testbed.rig import TelemetryLog, arm_linked, wait_linked

    p = argparse.ArgumentParser(prog="services.testbed.fault_probe")
    p.add_argument("--side", default="slave", help="the station whose figures are reported")
    p.add_argument("--after", type=float, default=4.0)
    add_zenoh_arguments(p)
    args = p.parse_args()
    session = open_session(make_config(args, "tool"))
    try:
        wait_linked(session, args.rig, link_s=20.0)
        armed, line = arm_linked(session, args.rig)  # the stations start disarmed
        if not armed:
            raise SystemExit(f"fault probe: {line}")
        log = TelemetryLog(session, args.rig)
        try:
            for side in ("slave", "master"):
                ask(session, args.rig, side, "scenario.start", {"name": "free-space"})
            time.sleep(4.0)
            print("READY", flush=True)
            word, t0, t1 = sys.stdin.readline().split()
            time.sleep(args.after)
            series = log.series(args.side)
        finally:
            log.close()
        print(json.dumps(measure(series, float(t0), float(t1))), flush=True)
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())


def partition(seconds: float, rig: str = "part") -> dict[str, Any]:
    """Master and slave in two network namespaces; their link goes down for ``seconds``. Returns
    the slave's figures (:func:`measure`), watched from inside the slave's host. Needs root."""
    import subprocess

    from services.testbed.netns import ROOT, Hosts

    with Hosts("a", "b") as h:
        va, vb = h.link("a", "10.239.0.1", "b", "10.239.0.2")
        h.spawn("a", ["master", "--rig", rig, "--listen", "tcp/10.239.0.1:7447", "--connect", "tcp/10.239.0.2:7448"])
        h.spawn("b", ["slave", "--rig", rig, "--listen", "tcp/10.239.0.2:7448", "--connect", "tcp/10.239.0.1:7447"])
        probe = subprocess.Popen(
            h.command(
                "b",
                [
                    sys.executable,
                    "-m",
                    "services.testbed.fault_probe",
                    "--rig",
                    rig,
                    "--connect",
                    "tcp/10.239.0.2:7448",
                    "--connect",
                    "tcp/10.239.0.1:7447",
                ],
            ),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        try:
            line = probe.stdout.readline()  # type: ignore[union-attr]
            if line.strip() != "READY":
                raise RuntimeError(f"fault probe: {line!r} {probe.stderr.read() if probe.stderr else ''}")
            t0 = time.monotonic()
            h.set_link("b", vb, up=False)
            time.sleep(seconds)
            h.set_link("b", vb, up=True)
            t1 = time.monotonic()
            out, err = probe.communicate(f"FAULT {t0} {t1}\n", timeout=60)
        finally:
            if probe.poll() is None:
                probe.kill()
        if probe.returncode != 0:
            raise RuntimeError(f"fault probe failed: {err}")
        result: dict[str, Any] = json.loads(out.strip().splitlines()[-1])
        return result
