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
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

from bilateral.config import SimConfig
from bilateral.controllers import ControlInput, Fntsmc, Pid
from bilateral.environment import Load
from bilateral.filters import SecondOrderZOH
from bilateral.model import NominalParams
from bilateral.observers import Afob, JointSample, Ndo, Rtob
from bilateral.plant import Measurement, RigParams, SimulatedAPAM
from bilateral.simulator import SimResult, simulate

RAD2DEG = 180.0 / math.pi


class IvpAPAM(SimulatedAPAM):
    """The same rig, each control period integrated by ``solve_ivp`` from scratch.

    A unilateral wall is integrated as a hybrid system: its branch (pushing or not) is carried
    explicitly and switched at located events. Left to the right-hand side, the first stage after
    a touch sees the old branch and the embedded error estimate does not notice (measured: a
    1.6e-5 rad/s velocity error per touch at rtol 1e-12).
    """

    def __init__(self, nominal: NominalParams, rig: RigParams, load: Load | None,
                 method: str = "LSODA", rtol: float = 1e-6, atol: float = 1e-9) -> None:
        super().__init__(nominal, rig, None)
        self.world: Load = load if load is not None else self.load
        self.method, self.rtol, self.atol = method, rtol, atol
        self.pushing = False

    def step(self, delta_p_bar: float, tau_external_nm: float, dt_s: float) -> Measurement:
        pc1, pc2 = self.valve_commands(delta_p_bar)
        world = self.world
        switch = getattr(world, "switch", None)
        x = np.array([self.theta, self.omega, self.p1, self.p2])
        t, t_end = self.t_s, self.t_s + dt_s
        while t < t_end - 1e-15:
            pushing = self.pushing

            def rhs(tt: float, xx: np.ndarray) -> list[float]:
                if switch is None:
                    tau_w = world.torque(tt, xx[0], xx[1])
                elif pushing:
                    tau_w = world.ke * (xx[0] - world.theta_w) + world.be * xx[1]  # type: ignore[attr-defined]
                else:
                    tau_w = 0.0
                return self.rhs(tt, xx, pc1, pc2, tau_external_nm + tau_w)

            events = []
            if switch is not None:
                def event(tt: float, xx: np.ndarray) -> float:
                    return switch(xx[0], xx[1])
                event.terminal = True  # type: ignore[attr-defined]
                event.direction = -1.0 if pushing else 1.0  # type: ignore[attr-defined]
                events = [event]
            sol = solve_ivp(rhs, (t, t_end), x, method=self.method, events=events, rtol=self.rtol, atol=self.atol)
            x, t = sol.y[:, -1], float(sol.t[-1])
            if sol.status == 1:
                self.pushing = not pushing
        self.theta, self.omega, self.p1, self.p2 = (float(v) for v in x)
        self.t_s = t_end
        self.tau_ext = tau_external_nm + world.torque(t_end, self.theta, self.omega)
        return self.read()


def _timed(fn: Callable[[], SimResult]) -> tuple[SimResult, float]:
    t0 = time.perf_counter()
    r = fn()
    return r, time.perf_counter() - t0


def _max_diff_deg(a: SimResult, b: SimResult) -> float:
    d = max(np.max(np.abs(a.series["theta_m"] - b.series["theta_m"])),
            np.max(np.abs(a.series["theta_s"] - b.series["theta_s"])))
    return float(d) * RAD2DEG


def per_step_costs(n: int = 20000) -> list[tuple[str, float]]:
    """Mean cost [us] of one step of each law on a moving synthetic state."""
    nominal = NominalParams()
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
    plant = SimulatedAPAM(nominal, RigParams())
    cost("rig step (RK4, 5 ms)", lambda i: plant.step(0.1 * math.sin(i * 0.01), 0.0, dt))
    return out


def main(quick: bool = False) -> int:
    """Run the benchmark and print its figures."""
    duration = 6.0 if quick else 30.0
    print(f"# teleop bench sim ({duration:g} s scenarios, 5 ms control period, one process)\n")
    rows = []
    for scn in ("free-space", "contact-stiff"):
        cfg = SimConfig(scenario=scn, duration_s=duration)
        rk4, t_rk4 = min((_timed(lambda: simulate(cfg)) for _ in range(3)), key=lambda x: x[1])
        ivp, t_ivp = _timed(lambda: simulate(cfg, plant_factory=lambda n, r, l: IvpAPAM(n, r, l)))
        ref, _ = _timed(lambda: simulate(cfg, plant_factory=lambda n, r, l: IvpAPAM(n, r, l, "LSODA", 1e-10, 1e-13)))
        rows.append((scn, duration / t_rk4, duration / t_ivp, t_ivp / t_rk4,
                     _max_diff_deg(rk4, ivp), _max_diff_deg(rk4, ref), _max_diff_deg(ivp, ref)))
    print("| scenario | RK4 rig (x real time) | solve_ivp LSODA (x real time) | speed-up | "
          "max |Δθ| RK4 vs LSODA (deg) | RK4 vs tight (deg) | LSODA vs tight (deg) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for scn, a, b, sp, d1, d2, d3 in rows:
        print(f"| {scn} | {a:.0f} | {b:.1f} | {sp:.0f}x | {d1:.2e} | {d2:.2e} | {d3:.2e} |")
    print("\n(closed loop: angle differences include controller reactions to encoder counts that"
          " flip differently; 'tight' is LSODA with rtol 1e-10, atol 1e-13)\n")
    print("| per-step cost | µs |")
    print("|---|---:|")
    for name, us in per_step_costs(4000 if quick else 20000):
        print(f"| {name} | {us:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
