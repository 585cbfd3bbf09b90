"""Replay: a recorded station re-run offline through the same station code.

Fed the recorded inputs (its clock and measurements), the recorded newest received samples and the
journaled operations (:mod:`bilateral.journal`), a station built from the recorded configuration must
command the recorded pressure differences bit for bit. :func:`replay` yields each tick's commanded
delta P; :func:`verify` compares.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import Any

from .config import SimConfig
from .journal import perform
from .link import Received
from .plant import Measurement, SimWorld, Truth
from .sample import Sample, from_values
from .simulator import make_station
from .tick import Driver


def _num(x: Any) -> float:
    return math.nan if x is None else float(x)


class RecordedPlant:
    """The recorded measurements as a plant: each :meth:`read` gives the next tick's; what the
    station commands is kept (``commanded``), applied to nothing."""

    def __init__(self) -> None:
        self.world: SimWorld | None = None
        self.now: Mapping[str, Any] = {}
        self.commanded = math.nan

    def connect(self) -> None:
        pass

    def read(self) -> Measurement:
        i = self.now
        return Measurement(_num(i["theta_rad"]), _num(i["p1_bar"]), _num(i["p2_bar"]), _num(i["now_s"]))

    def command(self, delta_p_bar: float) -> float:
        self.commanded = delta_p_bar
        return delta_p_bar

    def close(self) -> None:
        pass

    def truth(self) -> Truth | None:
        return None


class RecordedLink:
    """The recorded newest received sample as a link: what the station had at each tick."""

    def __init__(self) -> None:
        self.rx: Received[Sample] | None = None

    def poll(self, now_s: float) -> Received[Sample] | None:
        return self.rx

    def send(self, sample: Sample, now_s: float) -> None:
        pass


def replay(
    side: str,
    config: SimConfig,
    inputs: Iterable[Mapping[str, Any]],
    received: Iterable[Mapping[str, Any]],
    ops: Iterable[Mapping[str, Any]],
) -> Iterator[tuple[int, float]]:
    """(tick, commanded delta P) for every recorded input, in order: the station built from the
    recorded configuration, driven tick by tick (:class:`bilateral.tick.Driver`) by the recorded
    plant and link, the journaled operations done before the ticks they preceded.

    Args:
        side: "master" or "slave".
        config: The recorded configuration.
        inputs: ``/<side>/input`` messages (tick, now_s, dt_s, theta_rad, p1_bar, p2_bar).
        received: ``/<side>/received`` messages (tick, sample, arrived_s, released_s, budget_s).
        ops: ``/<side>/op`` messages (tick, op, args).
    """
    station = make_station(side, config)
    plant, link = RecordedPlant(), RecordedLink()
    driver = Driver(station, plant, link)
    rx_by_tick: dict[int, list[Mapping[str, Any]]] = {}
    for r in received:
        rx_by_tick.setdefault(int(r["tick"]), []).append(r)
    ops_by_tick: dict[int, list[Mapping[str, Any]]] = {}
    for o in ops:
        ops_by_tick.setdefault(int(o["tick"]), []).append(o)
    for inp in inputs:
        tick = int(inp["tick"])
        for o in ops_by_tick.get(tick, ()):
            perform(station, o["op"], dict(o["args"]), config.scenarios)
        for r in rx_by_tick.get(tick, ()):
            link.rx = Received(
                from_values(r["sample"]), _num(r["arrived_s"]), _num(r["released_s"]), _num(r["budget_s"])
            )
        plant.now = inp
        out = driver.tick(tick, _num(inp["now_s"]), _num(inp["dt_s"]))
        yield tick, out.delta_p_bar


def verify(
    side: str,
    config: SimConfig,
    inputs: Sequence[Mapping[str, Any]],
    received: Sequence[Mapping[str, Any]],
    ops: Sequence[Mapping[str, Any]],
    states: Sequence[Mapping[str, Any]],
) -> dict[str, Any]:
    """Replay ``side`` and compare with the recorded ``delta_p_bar`` of each ``/<side>/state``.

    Returns:
        ``ticks`` compared, ``mismatches``, ``first_tick`` of a mismatch (None), ``max_abs_diff_bar``.
    """
    recorded = {int(s["tick"]): _num(s["delta_p_bar"]) for s in states}
    n = bad = 0
    first: int | None = None
    worst = 0.0
    for tick, dp in replay(side, config, inputs, received, ops):
        want = recorded.get(tick)
        if want is None:
            continue
        n += 1
        if dp != want and not (math.isnan(dp) and math.isnan(want)):
            bad += 1
            worst = max(worst, abs(dp - want))
            first = tick if first is None else first
    return {"side": side, "ticks": n, "mismatches": bad, "first_tick": first, "max_abs_diff_bar": worst}
