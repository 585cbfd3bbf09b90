"""Lock-step simulation: both stations and both rigs stepped in one process on simulated time.

The stations are the same objects the networked processes run; only the clock (``SimClock``)
and the link (``DelayLine``) differ. Each tick both stations read the newest sample their link
has released, compute, and send; a sample sent at tick k is visible from tick k+1 at zero delay,
as it would be over a real network. Same configuration and seed give identical results.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from . import metrics
from .config import SimConfig
from .environment import Load, Operator, Wall
from .link import DelayLine, SimClock
from .model import NominalParams
from .observers import OBSERVERS
from .plant import RigParams, SimulatedAPAM
from .station import MasterStation, SlaveStation

#: Builds a rig: (nominal, rig parameters, load or None) -> plant.
PlantFactory = Callable[[NominalParams, RigParams, "Load | None"], SimulatedAPAM]

CHANNELS = (
    "t", "theta_d", "theta_mf", "theta_m", "theta_s", "theta_m_enc", "theta_s_enc",
    "omega_m", "omega_s", "theta_sd", "tau_md", "tau_sd", "tau_hat_md", "tau_hat_sd",
    "tau_sd_reflected", "tau_m_cmd", "tau_s_cmd", "dp_m", "dp_s", "p1_m", "p2_m", "p1_s", "p2_s",
    "fade", "rtt_m", "rtt_s",
    *(f"est_m_{n}" for n in OBSERVERS), *(f"est_s_{n}" for n in OBSERVERS),
)


class SimResult:
    """A finished run.

    Attributes:
        config: The configuration it ran.
        series: Channel name -> array, one entry per control tick (SI units).
        metrics: The paper's indices (see :mod:`bilateral.metrics`).
        wall_theta_rad: Wall position, None in free space.
    """

    def __init__(self, config: SimConfig, series: dict[str, np.ndarray], wall_theta_rad: float | None) -> None:
        self.config = config
        self.series = series
        self.wall_theta_rad = wall_theta_rad
        self.metrics = metrics.compute(series, wall_theta_rad)


def build(config: SimConfig, plant_factory: PlantFactory | None = None):  # type: ignore[no-untyped-def]
    """The two stations, two rigs and two delay lines of a run, wired but not started."""
    scn = config.resolve_scenario()
    make = plant_factory or (lambda n, r, l: SimulatedAPAM(n, r, l))
    op = Operator(config.operator, scn.intent) if scn.intent is not None else None
    wall = Wall(scn.wall) if scn.wall is not None else None
    master_plant = make(config.nominal, config.master_rig, op)
    slave_plant = make(config.nominal, config.slave_rig, wall)
    master = MasterStation(config.master, config.nominal, config.impedance, config.watchdog,
                           config.encoder_quantum("master"))
    master.set_task(scn.reference, scn.impedance, 0.0)
    slave = SlaveStation(config.slave, config.nominal, config.reference_filter, config.watchdog,
                         config.encoder_quantum("slave"))
    clock = SimClock()
    ln = config.link
    m2s = DelayLine(clock, ln.m2s_delay_s, ln.jitter_s, ln.loss, seed=2 * config.seed)
    s2m = DelayLine(clock, ln.s2m_delay_s, ln.jitter_s, ln.loss, seed=2 * config.seed + 1)
    return scn, clock, master, slave, master_plant, slave_plant, m2s, s2m, wall


def simulate(
    config: SimConfig,
    progress: Callable[[float], None] | None = None,
    plant_factory: PlantFactory | None = None,
) -> SimResult:
    """Run one configuration to the end.

    Args:
        config: What to run.
        progress: Called now and then with the fraction done (0..1).
        plant_factory: Replaces the RK4 rig (the benchmark's solve_ivp baseline uses it).

    Returns:
        The recorded run with its metrics.
    """
    scn, clock, master, slave, mp, sp, m2s, s2m, wall = build(config, plant_factory)
    dt = config.dt_s
    n = int(round(config.run_length_s() / dt))
    rec: dict[str, list[float]] = {c: [] for c in CHANNELS}
    ap = {c: rec[c].append for c in CHANNELS}
    transport = config.link.transport_s
    mm, ms = mp.read(), sp.read()
    every = max(1, n // 50)
    m_est, s_est = master.bank.estimates, slave.bank.estimates
    for k in range(n):
        t = k * dt
        clock.t_s = t
        dpm, sample_m = master.step(mm.theta_rad, mm.p1_bar, mm.p2_bar, s2m.latest(), t, dt)
        dps, sample_s = slave.step(ms.theta_rad, ms.p1_bar, ms.p2_bar, m2s.latest(), t, dt)
        m2s.send(sample_m, t + transport)
        s2m.send(sample_s, t + transport)
        tm, ts = mm.truth, ms.truth
        ap["t"](t)
        ap["theta_d"](master.theta_d)
        ap["theta_mf"](master.ref[0])
        ap["theta_m"](tm.theta_rad)
        ap["theta_s"](ts.theta_rad)
        ap["theta_m_enc"](mm.theta_rad)
        ap["theta_s_enc"](ms.theta_rad)
        ap["omega_m"](tm.omega_rad_s)
        ap["omega_s"](ts.omega_rad_s)
        ap["theta_sd"](slave.ref[0])
        ap["tau_md"](tm.tau_ext_nm)
        ap["tau_sd"](ts.tau_ext_nm)
        ap["tau_hat_md"](master.tau_hat_nm)
        ap["tau_hat_sd"](slave.tau_hat_nm)
        ap["tau_sd_reflected"](master.tau_sd_hat_nm)
        ap["tau_m_cmd"](master.tau_cmd_nm)
        ap["tau_s_cmd"](slave.tau_cmd_nm)
        ap["dp_m"](dpm)
        ap["dp_s"](dps)
        ap["p1_m"](tm.p1_bar)
        ap["p2_m"](tm.p2_bar)
        ap["p1_s"](ts.p1_bar)
        ap["p2_s"](ts.p2_bar)
        ap["fade"](master.fade)
        ap["rtt_m"](master.rtt_s)
        ap["rtt_s"](slave.rtt_s)
        for name in OBSERVERS:
            ap["est_m_" + name](m_est[name])
            ap["est_s_" + name](s_est[name])
        mm = mp.step(dpm, 0.0, dt)
        ms = sp.step(dps, 0.0, dt)
        if progress is not None and k % every == 0:
            progress(k / n)
    if progress is not None:
        progress(1.0)
    series = {c: np.asarray(v, dtype=float) for c, v in rec.items()}
    return SimResult(config, series, wall.theta_w if wall is not None else None)


def summary(result: SimResult, wall_s: float) -> dict[str, object]:
    """The JSON object ``teleop sim --json`` prints (documented in the README)."""
    cfg = result.config
    return {
        "scenario": cfg.scenario,
        "controller": cfg.master.controller if cfg.master.controller == cfg.slave.controller else
        {"master": cfg.master.controller, "slave": cfg.slave.controller},
        "observer": cfg.master.observer if cfg.master.observer == cfg.slave.observer else
        {"master": cfg.master.observer, "slave": cfg.slave.observer},
        "delay_ms": {"m2s": cfg.link.m2s_delay_s * 1e3, "s2m": cfg.link.s2m_delay_s * 1e3},
        "duration_s": float(len(result.series["t"]) * cfg.dt_s),
        "wall_s": wall_s,
        "realtime_factor": (len(result.series["t"]) * cfg.dt_s) / wall_s if wall_s > 0 else math.inf,
        "metrics": result.metrics,
    }

