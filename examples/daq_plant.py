"""A skeleton driver for a real APAM rig: the four methods of the station's Plant interface on a DAQ card.

Shows what replacing the simulated arm with hardware takes: a class with ``connect``, ``read``,
``command`` and ``close``, nothing else (the simulated rig's surroundings and ground truth are
``bilateral.plant.Simulated``, which a real rig does not have). It talks to a :class:`Device`, the few calls a DAQ
card offers; :class:`PlaceholderDevice` marks where your card's library goes. The paper's rig
reads the joint with a PCI-QUAD04 quadrature counter (1024 pulses x4 per revolution) and the two
muscle pressures on PCI-1711 analogue inputs, and drives two proportional pressure regulators
from its analogue outputs (0-10 V for 0-10 bar here; set :class:`Wiring` to your rig).

Run a station on it::

    teleop slave --plant daq-example    (or --plant examples.daq_plant:make_plant)

The station calls ``read`` once per tick and ``command`` once per tick; the valves hold the last
command in between. ``close`` leaves both muscles at the balanced pressure P0, whatever ended the
loop.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Protocol

from bilateral.plant import Measurement


class Device(Protocol):
    """The DAQ card, as few calls as a driver needs."""

    def open(self) -> None:
        """Open the card (and zero nothing: the driver keeps its own encoder offset)."""
        ...

    def encoder_counts(self) -> int:
        """The quadrature counter's value."""
        ...

    def analog_in(self, channel: int) -> float:
        """Voltage on an analogue input [V]."""
        ...

    def analog_out(self, channel: int, volts: float) -> None:
        """Set an analogue output [V]."""
        ...

    def close(self) -> None:
        """Release the card."""
        ...


class PlaceholderDevice:
    """Where your card's library goes: every call says so until it is replaced."""

    def _todo(self, *_: Any) -> Any:
        raise NotImplementedError("examples/daq_plant.py: replace PlaceholderDevice with your DAQ card's calls")

    open = encoder_counts = analog_in = analog_out = close = _todo


@dataclasses.dataclass(frozen=True)
class Wiring:
    """How the card is wired to the rig."""

    counts_per_rev: int = 4096  # 1024-pulse encoder read x4 (quadrature)
    pressure_in: tuple[int, int] = (0, 1)  # analogue inputs of the muscle 1 and 2 pressure sensors
    valve_out: tuple[int, int] = (0, 1)  # analogue outputs to the muscle 1 and 2 regulators
    bar_per_volt_in: float = 1.0  # sensor: 0-10 V for 0-10 bar
    volt_per_bar_out: float = 1.0  # regulator: 0-10 V for 0-10 bar
    p0_bar: float = 3.0  # balanced pressure of both muscles
    dp_max_bar: float = 3.0  # largest antagonistic difference the rig accepts
    p_max_bar: float = 8.0  # regulator limit


class DaqPlant:
    """A real rig behind a :class:`Device`, as a station's Plant."""

    def __init__(self, device: Device, clock: Any, wiring: Wiring = Wiring()) -> None:
        self.device = device
        self.clock = clock
        self.wiring = wiring
        self._count0 = 0

    def connect(self) -> None:
        """Open the card, take the current encoder position as zero, balance the valves."""
        self.device.open()
        self._count0 = self.device.encoder_counts()
        self.command(0.0)

    def read(self) -> Measurement:
        w, d = self.wiring, self.device
        theta = (d.encoder_counts() - self._count0) * 2.0 * math.pi / w.counts_per_rev
        p1 = d.analog_in(w.pressure_in[0]) * w.bar_per_volt_in
        p2 = d.analog_in(w.pressure_in[1]) * w.bar_per_volt_in
        return Measurement(theta, p1, p2, self.clock.now())

    def command(self, delta_p_bar: float) -> float:
        """P1, P2 = P0 +- dP on the regulators, dP clamped (NaN: balanced); returns dP applied."""
        w = self.wiring
        dp = 0.0 if delta_p_bar != delta_p_bar else min(max(delta_p_bar, -w.dp_max_bar), w.dp_max_bar)
        for channel, p in zip(w.valve_out, (w.p0_bar + dp, w.p0_bar - dp), strict=True):
            self.device.analog_out(channel, min(max(p, 0.0), w.p_max_bar) * w.volt_per_bar_out)
        return dp

    def close(self) -> None:
        """Balance the valves, then release the card."""
        try:
            self.command(0.0)
        finally:
            self.device.close()


def make_plant(side: str, config: Any, clock: Any, period_s: float) -> DaqPlant:
    """The factory ``--plant daq-example`` names (``examples.daq_plant:make_plant``): one rig per station process."""
    n = config.nominal
    rig = config.master_rig if side == "master" else config.slave_rig
    wiring = Wiring(
        counts_per_rev=rig.encoder_counts or 4096, p0_bar=n.p0_bar, dp_max_bar=n.dp_max_bar, p_max_bar=n.p_max_bar
    )
    return DaqPlant(PlaceholderDevice(), clock, wiring)
