"""Faults and what they do to the arm (``teleop bench faults``): one table, beside the no-fault run.

Each row runs free space on real stations, injects one fault, and reports from the slave's
telemetry (or the stalled station's own): when the watchdog saw the outage, the largest delta P
step and reference step in the 3 s before and after, and when the link was back. Faults: a
SIGSTOP of either station for 0.5, 2 and 5 s; a partition of 3 and 10 s between two network
namespaces (root only; the row says why when it cannot run); a restart of the router the
stations reach each other through; and a flood of 20,000 garbage messages a second for 2 s.
Prints, asserts nothing.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from typing import Any

import numpy as np

from protocol import keys
from protocol.client import ask
from services.testbed.fault_probe import measure, partition
from services.testbed.netns import why_not
from services.testbed.rig import ROOT, Rig, TelemetryLog, arm_linked, free_port, running_rig, wait_linked


def _free_space(rig: Any, s: Any) -> None:
    for side in ("slave", "master"):
        ask(s, rig.name, side, "scenario.start", {"name": "free-space"})


def _with_log(rig: Any, s: Any, watch: str, fault: Any, rows_may_be_missed: bool = False) -> dict[str, Any]:
    log = TelemetryLog(s, rig.name)
    try:
        _free_space(rig, s)
        time.sleep(4.0)
        t0 = time.monotonic()
        fault()
        t1 = time.monotonic()
        time.sleep(4.0)
        series = log.series(watch)
    finally:
        log.close()
    return measure(series, t0, t1, rows_may_be_missed=rows_may_be_missed)


def baseline() -> dict[str, Any]:
    with running_rig() as (rig, s):
        return _with_log(rig, s, "slave", lambda: time.sleep(0.0))


def stall(side: str, seconds: float) -> dict[str, Any]:
    with running_rig() as (rig, s):

        def fault() -> None:
            os.kill(rig.procs[side].pid, signal.SIGSTOP)
            time.sleep(seconds)
            os.kill(rig.procs[side].pid, signal.SIGCONT)

        return _with_log(rig, s, side, fault)


def flood(rate_hz: float = 20_000.0, seconds: float = 2.0) -> dict[str, Any]:
    with running_rig() as (rig, s):
        pub = s.declare_publisher(keys.samples(rig.name, "m2s"))
        rng = np.random.default_rng(5)
        junk = [bytes(rng.integers(0, 256, 40, dtype=np.uint8)) for _ in range(256)]

        def fault() -> None:
            end, k = time.monotonic() + seconds, 0
            while time.monotonic() < end:
                for _ in range(int(rate_hz / 1000)):
                    pub.put(junk[k % 256])
                    k += 1
                time.sleep(0.001)

        try:
            return _with_log(rig, s, "slave", fault)
        finally:
            pub.undeclare()


def router_restart() -> dict[str, Any]:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"

    def start_router() -> subprocess.Popen[str]:
        return subprocess.Popen(
            [sys.executable, "-m", "services.cli", "router", "--listen", endpoint],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            text=True,
        )

    router = start_router()
    rig = Rig()
    try:
        time.sleep(1.0)
        for side in ("master", "slave"):
            rig.procs[side] = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "services.cli",
                    side,
                    "--rig",
                    rig.name,
                    "--mode",
                    "client",
                    "--connect",
                    endpoint,
                ],
                cwd=ROOT,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                text=True,
            )
        import zenoh

        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", f'["{endpoint}"]')
        s = zenoh.open(conf)
        try:
            wait_linked(s, rig.name, link_s=30.0)  # via the router
            armed, line = arm_linked(s, rig.name)
            assert armed, line

            def fault() -> None:
                nonlocal router
                router.kill()
                router.wait()
                time.sleep(1.0)
                router = start_router()

            # the tool's own session goes through the router too: what it misses is not telemetry
            # lost by the stations, so the slave's figures are read after the router is back
            return _with_log(rig, s, "slave", fault, rows_may_be_missed=True)
        finally:
            s.close()
    finally:
        rig.stop_all()
        router.kill()
        router.wait()


def _row(label: str, fn: Any) -> tuple[str, dict[str, Any] | str]:
    print(f"{label} ...", file=sys.stderr, flush=True)
    try:
        return label, fn()
    except Exception as err:  # a row that cannot run says why; the others still run
        return label, f"did not run: {err}"


def hostile() -> int:
    """The adversarial run's attacks (services/testbed/attacks.py), each with its figures."""
    import math

    from services.testbed import attacks

    out: list[tuple[str, dict[str, Any]]] = []
    with running_rig("--coupling", "wave") as (rig, s):
        for direction in ("s2m", "m2s"):
            out.append(
                (
                    f"wave = 1e4 on {direction} (wave coupling, at rest)",
                    attacks.one_forgery(s, rig, direction, wave=1e4),
                )
            )
        out.append(("wave = 9 on s2m (in the port's range: accepted)", attacks.one_forgery(s, rig, "s2m", wave=9.0)))
    with running_rig() as (rig, s):
        _free_space(rig, s)
        for label, direction, fields in (
            ("stamp 150 ms ahead", "m2s", {"ahead_s": 0.15}),
            ("stamp 150 ms ahead", "s2m", {"ahead_s": 0.15}),
            ("sequence + 1e9", "m2s", {"seq_step": 10**9}),
            ("tau_hat = 13 N m, copied 3 samples ahead (its energies then lag)", "s2m", {"tau_hat_nm": 13.0}),
        ):
            out.append((f"{label} on {direction}", attacks.one_forgery(s, rig, direction, **fields)))
        out.append(("4 s of m2s replayed 10 s later", attacks.replay(s, rig)))
        for side in ("master", "slave"):
            ask(s, rig.name, side, "scenario.stop", {})
        out.append(
            (
                "fake master, +-0.4 deg at the loop's rate (real one killed)",
                attacks.fake_master(s, rig, math.radians(0.4), 3.0, True, 4),
            )
        )
        out.append(
            ("fake master, +-0.1 deg at the loop's rate", attacks.fake_master(s, rig, math.radians(0.1), 3.0, False, 1))
        )
    print("# teleop bench faults --hostile: one forged sample (or stream) each, forged on top of the live stream\n")
    print(
        "| attack | door | reflected torque max / steady (N m) | travel after / steady span (deg) | "
        "ΔP step after / steady (bar) | outage (s) |"
    )
    print("|---|---|---:|---:|---:|---:|")
    for label, d in out:
        if "sign_changes_per_s_attack" in d:
            print(
                f"| {label} | {d['door']} | – | reference p-p {d['ref_pp_attack_deg']:.2f} | "
                f"{d['dp_step_attack_bar']:.3f} / {d['dp_step_steady_bar']:.3f}; p-p {d['dp_pp_attack_bar']:.3f} / "
                f"{d['dp_pp_steady_bar']:.3f}; sign changes {d['sign_changes_per_s_attack']:.0f} / "
                f"{d['sign_changes_per_s_steady']:.0f} per s | – |"
            )
            continue
        print(
            f"| {label} | {d['door']} | {d['reflected_max_nm']:.3f} / {d['reflected_steady_nm']:.3f} | "
            f"{d['travel_deg']:.2f} / {d['travel_steady_deg']:.2f} | {d['dp_step_after_bar']:.3f} / "
            f"{d['dp_step_steady_bar']:.3f} | "
            f"{d['outage_s']:.3f} |"
        )
    print(
        "\n(door: what each station's door said of the forgery; steady: the same station over the same span "
        "before it. The dashboard's, certificates' and files' attacks are tests: tests/test_dashboard_guard.py, "
        "tests/test_secure.py, tests/test_hostile_files.py.)"
    )
    return 0


def main(quick: bool = False, hostile_only: bool = False) -> int:
    """Run every fault and print the table (``hostile_only``: the attacks instead)."""
    if hostile_only:
        return hostile()
    rows = [_row("no fault (baseline)", baseline)]
    for side in ("slave", "master"):
        for secs in (2.0,) if quick else (0.5, 2.0, 5.0):
            rows.append(_row(f"{side} stalled {secs:g} s (SIGSTOP)", lambda side=side, secs=secs: stall(side, secs)))
    reason = why_not()
    for secs in (3.0,) if quick else (3.0, 10.0):
        rows.append(
            (f"partition {secs:g} s (veth down)", f"did not run: {reason}")
            if reason
            else _row(f"partition {secs:g} s (veth down)", lambda secs=secs: partition(secs))
        )
    rows.append(_row("router killed, restarted after 1 s", router_restart))
    rows.append(_row("flood: 20k garbage samples/s for 2 s", flood))
    print("# teleop bench faults: free space, figures of the slave (of the stalled station for stalls)\n")
    print(
        "| fault | detection (ms) | ΔP step before / after (bar) | reference step before / after (deg) | relink (ms) |"
    )
    print("|---|---:|---:|---:|---:|")
    for label, r in rows:
        if isinstance(r, str):
            print(f"| {label} | {r} | | | |")
            continue
        det = "–" if r["detect_s"] is None else f"{r['detect_s'] * 1e3:.0f}"
        if r.get("rows_may_be_missed") and r["rows_missing_s"] > 0.1:  # rows the watcher missed: an upper bound
            det = f"≤ {det} (telemetry missing {r['rows_missing_s']:.1f} s)"
        rel = "–" if r["relink_s"] is None else f"{r['relink_s'] * 1e3:.0f}"
        print(
            f"| {label} | {det} | {r['dp_step_before_bar']:.3f} / {r['dp_step_after_bar']:.3f} | "
            f"{r['ref_step_before_deg']:.3f} / {r['ref_step_after_deg']:.3f} | {rel} |"
        )
    print(
        "\n(detection: from the fault to the watchdog's first 'lost' (a stalled station notices at its resume); "
        "'–' where the link never dropped. "
        "Relink: from the end of the fault to 'ok' again. Steps: the largest change per tick in the 3 s "
        "before the fault and from the fault to 3 s after its end; across a stall, the change from the last tick "
        "before it to the first after it counts (the valves see it). The router row's watcher reaches the "
        "stations through that router: the rows it missed are not a step, and its detection is an upper bound.)"
    )
    return 0
