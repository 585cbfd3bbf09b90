"""Simulator speed and accuracy beside a scipy baseline (``teleop bench sim``).

Prints, asserts nothing:

* simulated seconds per wall second for the 30 s free-space and stiff-contact scenarios
  (one core, the fixed-step RK4 rig);
* the same closed loop with each rig integrated by ``scipy.integrate.solve_ivp`` (LSODA, restarted
  every control period, rtol 1e-6), its speed, and the largest true-angle difference between the
  two runs; plus a tight LSODA run (rtol 1e-10) both are compared with, so "equal accuracy" is a
  measured statement;
* the per-step cost of each law, observer, filter and the rig step in microseconds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from bilateral.config import SimConfig
from bilateral.controllers import ControlInput, Fntsmc, Pid
from bilateral.filters import SecondOrderZOH
from bilateral.link import SimClock
from bilateral.observers import Afob, JointSample, Ndo, Rtob
from bilateral.reference import IvpAPAM
from bilateral.simulator import SimResult, simulate, simulated_plant

RAD2DEG = 180.0 / math.pi


def _timed(fn: Callable[[], SimResult]) -> tuple[SimResult, float]:
    t0 = time.perf_counter()
    r = fn()
    return r, time.perf_counter() - t0


def _max_diff_deg(a: SimResult, b: SimResult) -> float:
    d = max(
        np.max(np.abs(a.master["theta_rad"] - b.master["theta_rad"])),
        np.max(np.abs(a.slave["theta_rad"] - b.slave["theta_rad"])),
    )
    return float(d) * RAD2DEG


def per_step_costs(n: int = 20000) -> list[tuple[str, float]]:
    """Mean cost [us] of one step of each law on a moving synthetic state."""
    rng = np.random.default_rng(0)
    th = np.cumsum(rng.normal(0, 1e-3, n))
    samples = [JointSample(float(th[i]), float(th[i] * 10), float(th[i] * 3)) for i in range(n)]
    inputs = [ControlInput(float(th[i]), float(th[i] * 5), float(th[i] * 0.9), 0.1, 0.0, 0.05) for i in range(n)]
    dt = 0.005
    out = []

    def cost(name: str, step: Callable[[int], object]) -> None:
        t0 = time.perf_counter()
        for i in range(n):
            step(i)
        out.append((name, (time.perf_counter() - t0) / n * 1e6))

    afob, ndo, rtob = Afob(), Ndo(), Rtob()
    cost("AFOB observer", lambda i: afob.step(samples[i], dt))
    cost("NDO observer", lambda i: ndo.step(samples[i], dt))
    cost("RTOB observer (with Kalman)", lambda i: rtob.step(samples[i], dt))
    fnt, tsmc, pid = Fntsmc(), Fntsmc(use_observer=False, reaching=False), Pid()
    cost("FNTSMC controller", lambda i: fnt.step(inputs[i], dt))
    cost("TSMC controller", lambda i: tsmc.step(inputs[i], dt))
    cost("PID controller", lambda i: pid.step(inputs[i], dt))
    z = SecondOrderZOH(0.015, 2.5, 10.0)
    cost("impedance filter (ZOH)", lambda i: z.step(float(th[i]), dt))
    clock = SimClock()
    plant = simulated_plant("slave", SimConfig(), clock, dt)
    plant.connect()

    def rig_tick(i: int) -> None:  # what a station does to its plant each tick
        plant.command(0.1 * math.sin(i * 0.01))
        clock.t_s += dt
        plant.read()

    cost("rig tick (command + read: RK4 over 5 ms)", rig_tick)
    return out


def compiled_rows(duration: float) -> None:
    """The whole lock-step loop compiled (:mod:`bilateral.lockstep`) beside the objects' run of the
    same configuration, in the same process: speed, and whether every record column is equal."""
    from bilateral import kernels

    if not kernels.available():
        print("(the compiled loop: numba is not installed, or TELEOP_KERNELS=python)\n")
        return
    t0 = time.perf_counter()
    simulate(SimConfig(scenario="free-space", duration_s=0.1), compiled=True)  # load (or compile) the kernel
    print(f"compiled loop loaded in {time.perf_counter() - t0:.2f} s (numba's import and its cache)\n")
    print(
        "| scenario | objects, plain Python (x real time) | whole loop compiled (x real time) | "
        "speed-up | µs per tick (both stations and rigs) | records equal to the bit |"
    )
    print("|---|---:|---:|---:|---:|---|")
    for scn in ("free-space", "contact-stiff", "contact-stiff-literal"):
        cfg = SimConfig(scenario=scn, duration_s=duration)
        plain, t_plain = _timed(lambda cfg=cfg: simulate(cfg, compiled=False))
        fast, t_fast = min((_timed(lambda cfg=cfg: simulate(cfg, compiled=True)) for _ in range(3)), key=lambda x: x[1])
        same = all(
            getattr(plain, s)[k].tobytes() == getattr(fast, s)[k].tobytes()
            for s in ("master", "slave")
            for k in plain.master
        )
        ticks = len(fast.t)
        print(
            f"| {scn} | {duration / t_plain:.0f} | {duration / t_fast:.0f} | {t_plain / t_fast:.0f}x | "
            f"{t_fast / ticks * 1e6:.2f} | {'yes' if same else 'NO'} |"
        )
    print("\n(a run's time includes building it and its metrics; the tick figure divides that by its ticks)\n")


def main(quick: bool = False) -> int:
    """Run the benchmark and print its figures."""
    duration = 6.0 if quick else 30.0
    print(f"# teleop bench sim ({duration:g} s scenarios, 5 ms control period, one process)\n")
    rows = []
    for scn in ("free-space", "contact-stiff"):
        cfg = SimConfig(scenario=scn, duration_s=duration)
        rk4, t_rk4 = min((_timed(lambda cfg=cfg: simulate(cfg)) for _ in range(3)), key=lambda x: x[1])
        ivp, t_ivp = _timed(lambda cfg=cfg: simulate(cfg, plant_factory=IvpAPAM.factory()))
        ref, _ = _timed(lambda cfg=cfg: simulate(cfg, plant_factory=IvpAPAM.factory("LSODA", 1e-10, 1e-13)))
        rows.append(
            (
                scn,
                duration / t_rk4,
                duration / t_ivp,
                t_ivp / t_rk4,
                _max_diff_deg(rk4, ivp),
                _max_diff_deg(rk4, ref),
                _max_diff_deg(ivp, ref),
            )
        )
    print(
        "| scenario | RK4 rig (x real time) | solve_ivp LSODA (x real time) | speed-up | "
        "max |Δθ| RK4 vs LSODA (deg) | RK4 vs tight (deg) | LSODA vs tight (deg) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for scn, a, b, sp, d1, d2, d3 in rows:
        print(f"| {scn} | {a:.0f} | {b:.1f} | {sp:.0f}x | {d1:.2e} | {d2:.2e} | {d3:.2e} |")
    print(
        "\n(closed loop: angle differences include controller reactions to encoder counts that"
        " flip differently; 'tight' is LSODA with rtol 1e-10, atol 1e-13)\n"
    )
    compiled_rows(duration)
    print("| per-step cost | µs |")
    print("|---|---:|")
    for name, us in per_step_costs(4000 if quick else 20000):
        print(f"| {name} | {us:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
