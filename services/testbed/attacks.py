"""The adversarial run's sample attacks against real stations, each measured the same way for the
test suite and for ``teleop bench faults --hostile``.

Every attack forges on top of the live stream (:class:`services.testbed.forger.Forger`: the live epoch, the
next sequence number), so it is judged by what it claims, not by a clumsy header. Each returns the
figures the issue asks for: the reflected torque, arm travel, the largest delta P step beside the
steady one, the outage (ticks the victim's link was down) and what the door said.
"""

from __future__ import annotations

import math
import os
import signal
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from protocol.client import ask

from .forger import Forger
from .rig import TelemetryLog

RAD2DEG = 180.0 / math.pi


def rss_mb(pid: int) -> float:
    """Resident memory of a process [MB] (Linux)."""
    with open(f"/proc/{pid}/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return math.nan


def _window(series: dict[str, np.ndarray], t0: float, t1: float) -> np.ndarray:
    return (series["mono"] >= t0) & (series["mono"] < t1)


def figures(
    series: dict[str, np.ndarray], t_attack: float, before_s: float = 3.0, after_s: float = 3.0
) -> dict[str, float]:
    """What one station did around ``t_attack``: steady vs after for the delta P step, reflected
    torque, travel from where it was, outage (link down) in ticks."""
    pre = _window(series, t_attack - before_s, t_attack)
    post = _window(series, t_attack, t_attack + after_s)
    dp = np.abs(np.diff(series["delta_p_bar"], prepend=series["delta_p_bar"][0]))
    theta = series["theta_rad"]
    at = theta[pre][-1] if pre.any() else 0.0
    period = float(np.median(np.diff(series["t_s"]))) if series["t_s"].size > 1 else math.nan
    return {
        "dp_step_steady_bar": float(dp[pre].max()) if pre.any() else math.nan,
        "dp_step_after_bar": float(dp[post].max()) if post.any() else math.nan,
        "reflected_max_nm": float(np.nanmax(np.abs(series["peer_tau_nm"][post]))) if post.any() else math.nan,
        "reflected_steady_nm": float(np.nanmax(np.abs(series["peer_tau_nm"][pre]))) if pre.any() else math.nan,
        "travel_deg": float(np.max(np.abs(theta[post] - at))) * RAD2DEG if post.any() else math.nan,
        "travel_steady_deg": float(np.ptp(theta[pre])) * RAD2DEG if pre.any() else math.nan,
        "outage_s": float(np.sum(series["link_ok"][post] < 0.5)) * period if post.any() else math.nan,
    }


def one_forgery(s: Any, rig: Any, direction: str, window_s: float = 2.5, **fields: Any) -> dict[str, Any]:
    """One forged sample on ``direction`` with ``fields`` (three sequence numbers ahead unless said,
    so the real sample of its number cannot beat it to the door); the victim's figures and what its
    door said."""
    fields.setdefault("seq_step", 3)
    victim = "slave" if direction == "m2s" else "master"
    log = TelemetryLog(s, rig.name)
    forger = Forger(s, rig.name, direction)
    try:
        time.sleep(window_s)
        before = ask(s, rig.name, victim, "status").data.get("sample_drops", {})
        t0 = time.monotonic()
        forger.forge(**fields)
        time.sleep(window_s)
        after = ask(s, rig.name, victim, "status").data.get("sample_drops", {})
        out: dict[str, Any] = figures(log.series(victim), t0, window_s, window_s)
    finally:
        forger.close()
        log.close()
    out["door"] = {k: v - before.get(k, 0) for k, v in after.items() if v != before.get(k, 0)}
    return out


def burst(
    s: Any, rig: Any, direction: str, make: Callable[[Forger, int], None], n: int, every_s: float = 0.0
) -> dict[str, Any]:
    """``n`` forgeries made by ``make(forger, i)``; figures of the victim around the first."""
    victim = "slave" if direction == "m2s" else "master"
    log = TelemetryLog(s, rig.name)
    forger = Forger(s, rig.name, direction)
    try:
        time.sleep(2.5)
        before = ask(s, rig.name, victim, "status").data.get("sample_drops", {})
        t0 = time.monotonic()
        for i in range(n):
            make(forger, i)
            if every_s:
                time.sleep(every_s)
        time.sleep(2.5)
        st = ask(s, rig.name, victim, "status").data
        out: dict[str, Any] = figures(log.series(victim), t0, 2.5, after_s=2.5 + n * every_s)
    finally:
        forger.close()
        log.close()
    after = st.get("sample_drops", {})
    out["door"] = {k: v - before.get(k, 0) for k, v in after.items() if v != before.get(k, 0)}
    out["link"], out["link_out"] = st.get("link"), st.get("link_out")
    return out


def replay(s: Any, rig: Any, capture_s: float = 4.0, later_s: float = 10.0) -> dict[str, Any]:
    """Capture ``capture_s`` of m2s, re-inject it ``later_s`` later at the rate it came."""
    from bilateral.sample import Sample
    from protocol.messages import ControlSample

    captured: list[Sample] = []
    sub = s.declare_subscriber(
        f"teleop/{rig.name}/m2s", lambda zs: captured.append(ControlSample.decode(zs.payload.to_bytes()))
    )
    time.sleep(capture_s)
    sub.undeclare()
    time.sleep(max(0.0, later_s - capture_s))

    def make(f: Forger, i: int) -> None:
        f.put(captured[i])

    out = burst(s, rig, "m2s", make, len(captured), every_s=0.005)
    out["replayed"] = len(captured)
    return out


def fake_master(
    s: Any, rig: Any, amplitude_rad: float, seconds: float = 4.0, kill: bool = True, epoch: int = 777
) -> dict[str, Any]:
    """The real master killed, a fake one (its own epoch) on m2s at the slave's rate, its angle
    alternating +-amplitude every tick (the Nyquist rate): how hard do the slave's valves chatter,
    against the same slave's steady state before."""
    from bilateral.sample import Sample

    log = TelemetryLog(s, rig.name)
    forger = Forger(s, rig.name, "m2s")
    try:
        time.sleep(3.0)
        t_pre = time.monotonic()
        if kill:
            os.kill(rig.procs["master"].pid, signal.SIGKILL)
        time.sleep(0.3)
        t0 = time.monotonic()
        k = 0
        while time.monotonic() < t0 + seconds:
            sign = 1.0 if k % 2 else -1.0
            forger.put(
                Sample(
                    k,
                    time.monotonic(),
                    sign * amplitude_rad,
                    -sign * amplitude_rad / 0.005,
                    0.0,
                    -1,
                    0.0,
                    epoch=epoch,
                    rx_ok=1,
                )
            )
            k += 1
            time.sleep(0.005)
        st = ask(s, rig.name, "slave", "status").data
        series = log.series("slave")
    finally:
        forger.close()
        log.close()
    dp = series["delta_p_bar"]
    t = series["mono"]

    def chatter(a: float, b: float) -> tuple[float, float, float]:
        w = (t >= a) & (t < b)
        d = dp[w]
        flips = float(np.sum(np.diff(np.sign(d)) != 0)) / max(b - a, 1e-9)
        return flips, float(np.ptp(d)) if d.size else math.nan, float(np.abs(np.diff(d)).max()) if d.size > 1 else 0.0

    steady, attacked = chatter(t_pre - 3.0, t_pre), chatter(t0 + 0.5, t0 + seconds)
    return {
        "sign_changes_per_s_steady": steady[0],
        "sign_changes_per_s_attack": attacked[0],
        "dp_pp_steady_bar": steady[1],
        "dp_pp_attack_bar": attacked[1],
        "dp_step_steady_bar": steady[2],
        "dp_step_attack_bar": attacked[2],
        "ref_pp_attack_deg": float(np.ptp(series["ref_rad"][(t >= t0 + 0.5) & (t < t0 + seconds)])) * RAD2DEG,
        # the slave's link going down during the attack: it then holds, and glides back on
        "link_trips_attack": int(
            np.sum(np.diff((series["link_ok"][(t >= t0) & (t < t0 + seconds)] >= 0.5).astype(int)) < 0)
        ),
        "door": st.get("sample_drops", {}),
    }
