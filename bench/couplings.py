"""The delay couplings' cost (``teleop bench couplings``). Prints, asserts nothing:

* the per-tick cost of each coupling's master and slave half in microseconds, beside ``direct``
  (the baseline: the paper's coupling, which only passes values through);
* a whole simulated contact run per coupling: wall time and real-time factor, beside ``direct``;
* ``teleop experiment delay --quick`` (the stability map with 3 s holds) on all cores: wall time and
  runs per second (issue 20's goal: at most 3 s on 2 idle cores); without ``--quick``, the full map
  (27 s holds; goal at most 10 s) too.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time

from bilateral import coupling as cp
from bilateral.config import SimConfig, apply
from bilateral.sample import Sample
from bilateral.simulator import simulate


def per_tick_us(kind: str, n: int = 40000) -> tuple[float, float]:
    params = cp.CouplingParams(kind=kind)
    m = cp.make(params, "master", tau_max_nm=13.7, damping_nms_rad=2.5)
    s = cp.make(params, "slave", quantum_rad=2 * math.pi / 4096, joint_k_nm_rad=0.45)
    assert isinstance(m, cp.MasterCoupling) and isinstance(s, cp.SlaveCoupling)
    code = cp.CODE[kind]
    samples = []
    for i in range(n):
        t = i * 0.005
        x = Sample(
            i,
            t,
            0.1 * math.sin(t),
            0.1 * math.cos(t),
            0.5 + 0.2 * math.sin(3 * t),
            i - 1,
            0.0,
            code,
            1e-3 * i,
            5e-4 * i,
            0.2 * math.sin(2 * t),
            0.4,
            0.087,
            28.0 if i % 400 > 100 else 0.0,
        )
        samples.append(x)
    t0 = time.perf_counter()
    for x in samples:
        m.reflect(x, True, 1.0, x.theta_rad, x.omega_rad_s, -0.5, 0.005)
    t_m = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    for x in samples:
        s.reference(x, True, x.theta_rad, x.omega_rad_s, x.tau_hat_nm, 0.005)
        s.torque_window(x.theta_rad, x.omega_rad_s)
    t_s = (time.perf_counter() - t0) / n * 1e6
    return t_m, t_s


def whole_run(kind: str) -> tuple[float, float]:
    cfg = apply(
        SimConfig(),
        {"scenario": "contact-stiff", "coupling": {"kind": kind}, "link": {"m2s_delay_s": 0.5, "s2m_delay_s": 0.5}},
    )
    t0 = time.perf_counter()
    r = simulate(cfg)
    wall = time.perf_counter() - t0
    return wall, len(r.t) * cfg.dt_s / wall


def delay_map(quick: bool) -> dict[str, float]:
    cmd = [
        sys.executable,
        "-m",
        "services.cli",
        "experiment",
        "delay",
        "--json",
        "--quiet",
        *(["--quick"] if quick else []),
    ]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    total = time.perf_counter() - t0
    d = json.loads(out.stdout)
    return {
        "runs": len(d["runs"]),
        "wall_s": d["wall_s"],
        "total_s": total,
        "runs_per_s": d["runs_per_s"],
        "jobs": d["jobs"],
    }


def main(quick: bool = False) -> int:
    print(f"# Delay couplings ({os.cpu_count()} CPUs)\n")
    print("| coupling | master half µs/tick | slave half µs/tick |")
    print("|---|---:|---:|")
    for kind in cp.COUPLINGS:
        tm, ts = per_tick_us(kind, 10000 if quick else 40000)
        print(f"| {kind}{' (baseline)' if kind == 'direct' else ''} | {tm:.2f} | {ts:.2f} |")
    print("\n| coupling | contact-stiff 25 s at 500 ms: wall s | real-time factor |")
    print("|---|---:|---:|")
    for kind in cp.COUPLINGS:
        wall, rtf = whole_run(kind)
        print(f"| {kind}{' (baseline)' if kind == 'direct' else ''} | {wall:.2f} | {rtf:.0f}x |")
    print("\n| stability map | runs | processes | map wall s | incl. start-up s | runs/s |")
    print("|---|---:|---:|---:|---:|---:|")
    for q in (True,) if quick else (True, False):
        d = delay_map(q)
        label = "--quick (3 s holds; goal ≤ 3 s on 2 idle cores)" if q else "full (27 s holds; goal ≤ 10 s)"
        print(
            f"| {label} | {d['runs']:.0f} | {d['jobs']:.0f} | {d['wall_s']:.1f} | {d['total_s']:.1f} | "
            f"{d['runs_per_s']:.2f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main("--quick" in sys.argv))
