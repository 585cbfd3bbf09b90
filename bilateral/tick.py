"""One station tick, the same wherever a station runs.

The simulator, the real-time runtime and replay all step a station through :class:`Driver`:
read the plant, take the newest sample the link released, step the station, command the plant
(keeping what it applied), send the station's sample, record the tick and log what replay needs.
Each mode differs only in what it hands the driver: a plant (the simulated rig, a DAQ driver, the
recorded measurements) and a link (a delay line in memory, Zenoh, the recorded samples). The
operations done to a station between ticks (:mod:`bilateral.journal`) are the caller's; the
driver logs them before the step they precede.
"""

from __future__ import annotations

import math
from typing import Protocol

from .link import Received
from .plant import Plant, simulated
from .record import Record, TickLog
from .sample import Sample
from .station import Station, StepOutput
from .trust import Receiver


class Link(Protocol):
    """A station's side of the channel: the newest sample released to it, and its own outbound."""

    def poll(self, now_s: float) -> Received[Sample] | None:
        """The newest sample released by ``now_s`` (None before the first). Never blocks."""
        ...

    def send(self, sample: Sample, now_s: float) -> None:
        """Hand this tick's sample to the channel. Never blocks, never raises."""
        ...


class MemoryLink:
    """The lock-step simulator's link: this station's :class:`bilateral.trust.Receiver` (door and
    delay line) in, the peer's out, ``transport_s`` of pure wire time between."""

    def __init__(self, inbound: Receiver, outbound: Receiver, transport_s: float = 0.0) -> None:
        self.inbound, self.outbound, self.transport_s = inbound, outbound, transport_s

    def poll(self, now_s: float) -> Received[Sample] | None:
        return self.inbound.latest()

    def send(self, sample: Sample, now_s: float) -> None:
        self.outbound.accept(sample, now_s + self.transport_s)


class Driver:
    """Steps one station: ops logged -> read -> poll -> step -> command -> send -> record -> log.

    Attributes:
        station, plant, link: What it drives.
        record: The per-tick record (None: keep none).
        log: What replay needs of each tick (None: keep none).
        last: The last tick's :class:`bilateral.station.StepOutput`; ``applied_bar`` what the
            plant applied of it.
    """

    def __init__(
        self, station: Station, plant: Plant, link: Link, record: Record | None = None, log: TickLog | None = None
    ) -> None:
        self.station, self.plant, self.link = station, plant, link
        self.record, self.log = record, log
        self.last: StepOutput | None = None
        self.applied_bar = math.nan
        self.rx: Received[Sample] | None = None
        self.sim = simulated(plant)  # a simulated arm's world and truth (None on a real rig)

    def tick(self, k: int, now_s: float, dt: float, t_record_s: float | None = None) -> StepOutput:
        """Tick ``k`` at station time ``now_s`` (the record's time ``t_record_s``, default ``now_s``)."""
        log, plant = self.log, self.plant
        if log is not None:
            log.ops_before(k)
        meas = plant.read()
        sim = self.sim
        truth = sim.truth() if sim is not None else None
        rx = self.rx = self.link.poll(now_s)
        out = self.station.step(meas.theta_rad, meas.p1_bar, meas.p2_bar, rx, now_s, dt)
        applied = plant.command(out.delta_p_bar)
        self.applied_bar = math.nan if applied is None else float(applied)  # a driver may not say
        self.link.send(out.sample, now_s)
        if self.record is not None:
            world = sim.world if sim is not None else None
            self.record.add(
                now_s if t_record_s is None else t_record_s,
                meas,
                truth,
                rx,
                out,
                self.applied_bar,
                world.intent_rad() if world is not None else math.nan,
            )
        if log is not None:
            log.add(k, now_s, dt, meas, rx, out.sample)
        self.last = out
        return out
