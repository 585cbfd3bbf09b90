"""Lock-step simulation: both stations and both rigs stepped in one process on simulated time.

The stations are the same objects the networked processes run; only the clock (``SimClock``)
and the link (``DelayLine``) differ. Each tick the master reads the newest sample released to it,
computes and sends; then the slave does the same. A one-way delay D is the delay the samples see:
a sample sent at tick k is first used at the first tick at or after k Ts + D, so at D = 0 the
slave uses the master's sample of the same tick and the master the slave's previous one (the
ideal rig). ``link.transport_s`` adds a wire latency on top (default 0). Same configuration and
seed give identical results.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from . import metrics
from .config import SimConfig
from .environment import PushIntent, Wall
from .journal import perform
from .link import Clock, DelayLine, SimClock
from .params import as_dict
from .plant import Plant, SimulatedAPAM, simulated
from .record import Record, TickLog
from .sample import Sample
from .scenarios import Scenario
from .station import MasterStation, SlaveStation, Station
from .tick import Driver, MemoryLink
from .trust import Door, PeerLimits, Receiver

#: Builds one side's plant: (side, configuration, clock, control period) -> a :class:`Plant`.
PlantFactory = Callable[[str, SimConfig, Clock, float], Plant]


def simulated_plant(side: str, config: SimConfig, clock: Clock, period_s: float) -> Plant:
    """The project's simulated APAM rig for ``side``: the default plant factory everywhere.

    The rig advances on ``clock`` when read, at most four control periods at once (so a stalled
    real-time process resumes its rig instead of integrating the whole gap).
    """
    rig = config.master_rig if side == "master" else config.slave_rig
    return SimulatedAPAM(config.nominal, rig, clock=clock, max_advance_s=4 * period_s, operator=config.operator)


def make_station(side: str, config: SimConfig, epoch: int = 0) -> MasterStation | SlaveStation:
    """The station ``config`` describes for ``side``: the simulator, the real-time runtime and
    replay all build it here (``epoch``: the run's number its samples carry)."""
    q = config.encoder_quantum(side)
    if side == "master":
        return MasterStation(
            config.master, config.nominal, config.impedance, config.watchdog, q, config.coupling, epoch, config.arming
        )
    return SlaveStation(
        config.slave, config.nominal, config.reference_filter, config.watchdog, q, config.coupling, epoch, config.arming
    )


def make_door(side: str, config: SimConfig, station: Station) -> Door:
    """The door of ``side``'s station: what its peer's rig can send, judged against the station's
    coupling as it is now (the simulator and the networked stations build it here)."""
    coupling = functools.partial(getattr, station, "coupling_params")  # (a copied simulation copies it too)
    return Door(PeerLimits.of(config, side), coupling, config.watchdog.timeout_margin_s)


#: The epochs of a simulated run's stations (a simulation is one run; replay takes them from the file).
SIM_EPOCH = {"master": 1, "slave": 2}


class SimResult:
    """A finished run.

    Attributes:
        config: The configuration it ran.
        master: The master's per-tick record (:data:`bilateral.record.FIELDS`, SI units).
        slave: The slave's, tick for tick with the master's.
        metrics: The paper's indices (see :mod:`bilateral.metrics`).
        wall_theta_rad: Wall position, None in free space.
    """

    def __init__(
        self,
        config: SimConfig,
        master: dict[str, np.ndarray],
        slave: dict[str, np.ndarray],
        wall_theta_rad: float | None,
    ) -> None:
        self.config = config
        self.master = master
        self.slave = slave
        self.wall_theta_rad = wall_theta_rad
        self.logs: dict[str, TickLog] = {}  # what replay needs, when the run kept it
        self.drops: dict[str, dict[str, int]] = {}  # samples each station's door refused, by reason
        quantum = config.encoder_quantum("slave")
        self.metrics = metrics.compute(master, slave, wall_theta_rad, quantum)
        intent = config.resolve_scenario().intent
        push = (intent.down_s, intent.ramp_s) if isinstance(intent, PushIntent) else None
        ln = config.link
        self.metrics.update(
            metrics.coupling_metrics(
                master,
                slave,
                wall_theta_rad,
                config.dt_s,
                (ln.m2s_delay_s, ln.s2m_delay_s),
                push,
                config.nominal.dp_max_bar,
                quantum,
            )
        )

    @property
    def t(self) -> np.ndarray:
        """The ticks' times [s] (shared by both records)."""
        return self.master["t_s"]


def build(
    config: SimConfig, plant_factory: PlantFactory | None = None
) -> tuple[
    Scenario, SimClock, MasterStation, SlaveStation, Plant, Plant, DelayLine[Sample], DelayLine[Sample], Wall | None
]:
    """The two stations, two plants and two delay lines of a run, wired and connected."""
    scn = config.resolve_scenario()
    make = plant_factory or simulated_plant
    clock = SimClock()
    master_plant = make("master", config, clock, config.dt_s)
    slave_plant = make("slave", config, clock, config.dt_s)
    for side, plant in (("master", master_plant), ("slave", slave_plant)):
        plant.connect()
        sim = simulated(plant)
        if sim is not None and sim.world is not None:
            sim.world.start(scn, side)
    master = make_station("master", config, SIM_EPOCH["master"])
    slave = make_station("slave", config, SIM_EPOCH["slave"])
    assert isinstance(master, MasterStation) and isinstance(slave, SlaveStation)
    ln = config.link
    m2s: DelayLine[Sample] = DelayLine(clock, ln.m2s_delay_s, ln.jitter_s, ln.loss, seed=2 * config.seed)
    s2m: DelayLine[Sample] = DelayLine(clock, ln.s2m_delay_s, ln.jitter_s, ln.loss, seed=2 * config.seed + 1)
    wall = Wall(scn.wall) if scn.wall is not None else None
    return scn, clock, master, slave, master_plant, slave_plant, m2s, s2m, wall


class Simulation:
    """One run, stepped a tick at a time (tests reach into the stations and links between ticks).

    Attributes:
        master, slave: The stations.
        master_plant, slave_plant: The simulated rigs.
        m2s, s2m: The two delay lines (``configure`` them to change the network mid-run).
        clock: The simulated clock.
        k: Ticks done so far; ``n`` the run's length in ticks.
    """

    def __init__(self, config: SimConfig, plant_factory: PlantFactory | None = None, keep_log: bool = False) -> None:
        (
            self.scenario,
            self.clock,
            self.master,
            self.slave,
            self.master_plant,
            self.slave_plant,
            self.m2s,
            self.s2m,
            self.wall,
        ) = build(config, plant_factory)
        self.config = config
        self.dt = config.dt_s
        self.n = int(round(config.run_length_s() / self.dt))
        self.k = 0
        self.records = {"master": Record(), "slave": Record()}
        #: each station's receiving end (the door, then the delay line)
        self.inbound = {
            "slave": Receiver(self.m2s, make_door("slave", config, self.slave)),
            "master": Receiver(self.s2m, make_door("master", config, self.master)),
        }
        #: what replay needs of every tick (:class:`bilateral.record.TickLog`), when ``keep_log``
        self.logs = {"master": TickLog(), "slave": TickLog()} if keep_log else {}
        transport = config.link.transport_s
        #: each station's driver, master first (its sample reaches the slave's line in the same tick)
        self.drivers = {
            "master": Driver(
                self.master,
                self.master_plant,
                MemoryLink(self.inbound["master"], self.inbound["slave"], transport),
                self.records["master"],
                self.logs.get("master"),
            ),
            "slave": Driver(
                self.slave,
                self.slave_plant,
                MemoryLink(self.inbound["slave"], self.inbound["master"], transport),
                self.records["slave"],
                self.logs.get("slave"),
            ),
        }
        wall = None if self.scenario.wall is None else as_dict(self.scenario.wall)
        for side in ("master", "slave"):
            self.perform(side, "start_task", {"name": self.scenario.name, "wall": wall, "now_s": 0.0})

    def perform(self, side: str, op: str, args: dict[str, Any]) -> None:
        """Do a journaled operation to one station before the next tick (see :mod:`bilateral.journal`)."""
        station = self.master if side == "master" else self.slave
        perform(station, op, args, self.config.scenarios, self.logs[side].journal if self.logs else None)

    def step(self) -> None:
        """One control tick of both stations and both plants, recorded."""
        t = self.k * self.dt
        self.clock.t_s = t
        for driver in self.drivers.values():
            driver.tick(self.k, t, self.dt)
        self.k += 1

    def run(self, progress: Callable[[float], None] | None = None, compiled: bool | None = None) -> SimResult:
        """Step to the end; ``progress`` is called now and then with the fraction done.

        ``compiled``: run the whole loop compiled (:mod:`bilateral.lockstep`: the same kernels, the
        same records to the bit); None: where this process prefers compiling
        (:func:`bilateral.kernels.default`), numba is installed and the run is one the loop takes.

        Raises:
            RuntimeError: ``compiled=True`` without numba (or with ``TELEOP_KERNELS=python``).
            ValueError: ``compiled=True`` for a run the compiled loop does not take (it says why).
        """
        from . import kernels, lockstep

        if compiled is None:
            compiled = kernels.default() and kernels.available() and lockstep.unsupported(self) is None
        elif compiled and not kernels.available():
            raise RuntimeError("numba is not installed (or compiling is off: TELEOP_KERNELS=python)")
        if compiled:
            if progress is not None:
                progress(0.0)
            lockstep.run(self)
            if progress is not None:
                progress(1.0)
            return self.result()
        every = max(1, self.n // 50)
        while self.k < self.n:
            if progress is not None and self.k % every == 0:
                progress(self.k / self.n)
            self.step()
        if progress is not None:
            progress(1.0)
        return self.result()

    def result(self) -> SimResult:
        """What has been recorded so far, with its metrics (and the tick logs, if kept)."""
        r = SimResult(
            self.config,
            self.records["master"].arrays(),
            self.records["slave"].arrays(),
            self.wall.theta_w if self.wall is not None else None,
        )
        r.logs = self.logs
        r.drops = {side: dict(rx.drops) for side, rx in self.inbound.items()}
        return r

    def close(self) -> None:
        """Release both plants (a real device's driver needs it)."""
        self.master_plant.close()
        self.slave_plant.close()


def simulate(
    config: SimConfig,
    progress: Callable[[float], None] | None = None,
    plant_factory: PlantFactory | None = None,
    keep_log: bool = False,
    compiled: bool | None = None,
) -> SimResult:
    """Run one configuration to the end.

    Args:
        config: What to run.
        progress: Called now and then with the fraction done (0..1).
        plant_factory: Replaces the RK4 rig (the benchmark's solve_ivp baseline uses it).
        keep_log: Keep what replay needs (``result.logs``; a recording is written from it).
        compiled: The whole loop compiled, or not, or (None) where it pays: see :meth:`Simulation.run`.

    Returns:
        The recorded run with its metrics.
    """
    sim = Simulation(config, plant_factory, keep_log)
    try:
        return sim.run(progress, compiled)
    finally:
        sim.close()


def summary(result: SimResult, wall_s: float) -> dict[str, object]:
    """The JSON object ``teleop sim --json`` prints (documented in the README)."""
    cfg = result.config
    return {
        "scenario": cfg.scenario,
        "controller": cfg.master.controller
        if cfg.master.controller == cfg.slave.controller
        else {"master": cfg.master.controller, "slave": cfg.slave.controller},
        "observer": cfg.master.observer
        if cfg.master.observer == cfg.slave.observer
        else {"master": cfg.master.observer, "slave": cfg.slave.observer},
        "delay_s": cfg.link.emulation(),
        "coupling": cfg.coupling.kind,
        "duration_s": float(len(result.t) * cfg.dt_s),
        "wall_s": wall_s,
        "realtime_factor": (len(result.t) * cfg.dt_s) / wall_s if wall_s > 0 else math.inf,
        "metrics": result.metrics,
    }
