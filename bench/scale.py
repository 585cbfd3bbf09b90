"""Rig pairs sharing one router on this machine (``teleop bench scale``).

Starts one ``teleop router`` on loopback and then 1, 2, 4 and 8 master/slave pairs (each its own
rig name, Zenoh clients of that router, 200 Hz, the loop under SCHED_FIFO 50 when run as root, as
the tests run them), arms every pair (the table counts those that linked and armed: a machine that
cannot carry them all trips their links) and runs free space on all of them at once. Over the window it
prints, per number of pairs: the achieved loop rate, deadline misses per 10,000 ticks (each
station's, from its own counters), the stations' process CPU and the router's. The single pair
is the baseline of the same run. The most pairs are run once more with ``--spin-us 0`` (the stations
sleep to each deadline without the busy-wait before it): what a crowded machine gains from giving up
the last tenth of a millisecond of punctuality. Prints, asserts nothing.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
import uuid
from typing import Any

import numpy as np
import zenoh

from protocol.client import ask
from services.demo import stop_all
from services.testbed.rig import REALTIME, ROOT, arm_linked, cpu_s, free_port, wait_linked

SIDES = ("master", "slave")


def _spawn(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "services.cli", *args],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_listening(router: subprocess.Popen[str], port: int, timeout_s: float = 60.0) -> None:
    """Until the router accepts connections on ``port`` (its start takes a second or more on a
    loaded machine); a router that exits says why."""
    deadline = time.monotonic() + timeout_s
    while True:
        if router.poll() is not None:
            err = router.stderr.read() if router.stderr else ""
            raise RuntimeError(f"the router exited ({router.returncode}): {err[-400:]}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            if time.monotonic() > deadline:
                raise RuntimeError(f"the router did not listen on port {port} within {timeout_s:g} s") from None
            time.sleep(0.1)


def run_pairs(pairs: int, rate_hz: float, seconds: float, extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """``pairs`` rigs through one router, each station started with ``extra`` too; the window's figures."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    procs: list[subprocess.Popen[str]] = []
    router = _spawn("router", "--listen", endpoint)
    procs.append(router)
    rigs = [f"s{uuid.uuid4().hex[:7]}" for _ in range(pairs)]
    stations: dict[tuple[str, str], subprocess.Popen[str]] = {}
    prio = ("--rt-priority", "50") if REALTIME else ()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    session = None
    armed = 0
    try:
        _wait_listening(router, port)  # (a client that finds no router gives up: the stations, this session)
        for rig in rigs:
            for side in SIDES:
                stations[(rig, side)] = _spawn(
                    side,
                    "--rig",
                    rig,
                    "--mode",
                    "client",
                    "--connect",
                    endpoint,
                    "--rate-hz",
                    f"{rate_hz:g}",
                    *prio,
                    *extra,
                )
        procs += list(stations.values())
        session = zenoh.open(conf)
        for rig in rigs:  # a machine that cannot carry them all: the pairs that could not link or arm are counted
            try:
                wait_linked(session, rig, online_s=60.0, link_s=30.0)
            except AssertionError as err:
                print(f"rig {rig}: {err}", file=sys.stderr)
                continue
            ok, line = arm_linked(session, rig)
            if not ok:
                print(f"rig {rig}: {line}", file=sys.stderr)
                continue
            armed += 1
            for side in SIDES:
                assert ask(session, rig, side, "scenario.start", {"name": "free-space"}).ok
        time.sleep(1.0)  # settle
        before = {k: ask(session, k[0], k[1], "status").data for k in stations}
        cpu0 = {k: cpu_s(p.pid) for k, p in stations.items()}
        router0, t0 = cpu_s(router.pid), time.monotonic()
        time.sleep(seconds)
        wall = time.monotonic() - t0
        cpu = {k: (cpu_s(p.pid) - cpu0[k]) / wall * 100 for k, p in stations.items()}
        router_cpu = (cpu_s(router.pid) - router0) / wall * 100
        after = {k: ask(session, k[0], k[1], "status").data for k in stations}
    finally:
        if session is not None:
            session.close()
        stop_all(procs)  # type: ignore[arg-type]
    misses = np.array(
        [
            (after[k]["deadline_misses"] - before[k]["deadline_misses"])
            / max(after[k]["ticks"] - before[k]["ticks"], 1)
            * 1e4
            for k in stations
        ]
    )
    rates = np.array([after[k]["rate_hz"] for k in stations], dtype=float)
    links = sum(after[k]["link_trips"] - before[k]["link_trips"] for k in stations)
    return {
        "pairs": pairs,
        "how": " ".join(extra),
        "armed": armed,
        "rate_min": float(rates.min()),
        "rate_median": float(np.median(rates)),
        "misses_median": float(np.median(misses)),
        "misses_max": float(misses.max()),
        "cpu_station": float(np.mean(list(cpu.values()))),
        "cpu_total": float(sum(cpu.values()) + router_cpu),
        "router_cpu": router_cpu,
        "link_trips": int(links),
    }


def main(quick: bool = False) -> int:
    rate, seconds = 200.0, (8.0 if quick else 30.0)
    counts = (1, 4, 8) if quick else (1, 2, 4, 8)
    sched = "loop under SCHED_FIFO 50" if REALTIME else "normal scheduling (not root)"
    print(f"# teleop bench scale: rig pairs through one router, {rate:g} Hz, {sched}, {os.cpu_count()} cores\n")
    rows = []
    for n in counts:
        print(f"{n} pair(s) for {seconds:g} s ...", file=sys.stderr, flush=True)
        rows.append(run_pairs(n, rate, seconds))
    print(f"{counts[-1]} pair(s) for {seconds:g} s, --spin-us 0 ...", file=sys.stderr, flush=True)
    rows.append(run_pairs(counts[-1], rate, seconds, ("--spin-us", "0")))
    print(
        "| pairs | stations started with | armed | stations | rate min / median [Hz] | "
        "misses / 10k ticks, median / worst station | CPU per station [% of a core] | router [%] | "
        "all [% of the machine] | link trips |"
    )
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    cores = os.cpu_count() or 1
    for r in rows:
        print(
            f"| {r['pairs']} | {r['how'] or '(defaults)'} | {r['armed']} | {2 * r['pairs']} | "
            f"{r['rate_min']:.1f} / {r['rate_median']:.1f} | "
            f"{r['misses_median']:.1f} / {r['misses_max']:.1f} | {r['cpu_station']:.1f} | {r['router_cpu']:.1f} | "
            f"{r['cpu_total'] / cores:.0f} | {r['link_trips']} |"
        )
    base = rows[0]
    print(
        f"\n(the baseline is the single pair of the same run: {base['misses_max']:.1f} misses / 10k at worst, "
        f"{base['cpu_station']:.1f} % of a core per station)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main("--quick" in sys.argv))
