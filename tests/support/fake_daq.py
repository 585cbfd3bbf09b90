"""A fake DAQ card with an APAM arm behind it, for ``examples/daq_plant.py``'s driver.

The card speaks volts and counts, as a real one would; behind it the project's simulated rig
plays the arm (its physics advancing on the station's clock). So a station run through
``DaqPlant(FakeDevice(...))`` exercises the whole driver path, scaling and clamping included.
"""

from __future__ import annotations

import math
from typing import Any

from bilateral.plant import SimulatedAPAM
from examples.daq_plant import DaqPlant, Wiring


class FakeDevice:
    """Counts and volts of an arm simulated behind the card."""

    def __init__(self, rig: SimulatedAPAM, wiring: Wiring = Wiring()) -> None:
        self.rig = rig
        self.wiring = wiring
        self.volts_out = [0.0, 0.0]
        self.is_open = False
        self.closed_with: tuple[float, float] | None = None  # valve volts when the driver let go

    def open(self) -> None:
        self.rig.connect()
        self.is_open = True

    def encoder_counts(self) -> int:
        self.rig.read()  # the arm moves on the clock, under the last valve command
        return round(self.rig.theta * self.wiring.counts_per_rev / (2 * math.pi))

    def analog_in(self, channel: int) -> float:
        p = self.rig.p1 if channel == self.wiring.pressure_in[0] else self.rig.p2
        return p / self.wiring.bar_per_volt_in

    def analog_out(self, channel: int, volts: float) -> None:
        assert self.is_open, "the driver wrote to a closed card"
        self.volts_out[self.wiring.valve_out.index(channel)] = volts
        p1, p2 = (v / self.wiring.volt_per_bar_out for v in self.volts_out)
        self.rig.command((p1 - p2) / 2.0)  # the regulators: P0 +- dP

    def close(self) -> None:
        self.closed_with = (self.volts_out[0], self.volts_out[1])
        self.is_open = False


def make_plant(side: str, config: Any, clock: Any, period_s: float) -> DaqPlant:
    """``--plant tests.support.fake_daq:make_plant``: the example driver on a fake card."""
    rig = SimulatedAPAM(
        config.nominal,
        config.master_rig if side == "master" else config.slave_rig,
        clock=clock,
        max_advance_s=4 * period_s,
        operator=config.operator,
    )
    n = config.nominal
    return DaqPlant(FakeDevice(rig), clock, Wiring(p0_bar=n.p0_bar, dp_max_bar=n.dp_max_bar, p_max_bar=n.p_max_bar))
