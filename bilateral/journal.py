"""Everything that changes a station besides its ticks, as named operations with plain arguments.

A station is a deterministic function of its inputs (measurements, received samples, times) and of
the operations done to it between ticks: starting a task, preparing for a period, a stall of its own
loop, new laws or gains, new impedance, a new coupling. The simulator and the real-time runtime do
them through :func:`perform`, which also writes them to a journal (when one is given), and replay
performs the journaled operations again through the same function: what a recording says happened is
what the replay does, built the same way from the same numbers.
"""

from __future__ import annotations

from typing import Any

from .coupling import CouplingParams
from .environment import WallParams
from .params import with_values
from .scenarios import ScenarioParams, make_scenario
from .station import ImpedanceParams, SideParams, Station

#: One journal entry: (operation, JSON-able arguments).
Entry = tuple[str, dict[str, Any]]

OPS = ("start_task", "prepare", "on_stall", "apply_side", "set_impedance", "set_coupling", "arm", "disarm")


def perform(
    station: Station, op: str, args: dict[str, Any], scenarios: ScenarioParams, journal: list[Entry] | None = None
) -> None:
    """Do ``op`` to ``station`` (and append it to ``journal``).

    Args:
        station: The station.
        op: One of :data:`OPS`.
        args: ``start_task``: ``name``, ``wall`` (a wall mapping or None), ``now_s``; ``prepare``:
            ``dt``; ``on_stall``: ``now_s``; ``apply_side``: ``side`` (mapping); ``set_impedance``:
            ``params``, ``dt`` (or None); ``set_coupling``: ``params``, ``now_s``; ``arm``:
            ``now_s``; ``disarm``: ``why``, ``now_s``.
        scenarios: The configuration's scenario timing (``start_task`` builds the scenario from it).
        journal: Where the entry goes, None for none.

    Raises:
        ValueError: An unknown operation (a :class:`bilateral.params.ConfigError` for bad values).
    """
    if op == "start_task":
        wall = with_values(WallParams(), args["wall"]) if args.get("wall") is not None else None
        station.start_task(make_scenario(args["name"], scenarios, wall), args["now_s"])
    elif op == "prepare":
        station.prepare(args["dt"])
    elif op == "on_stall":
        station.on_stall(args["now_s"])
    elif op == "apply_side":
        station.apply_side(with_values(SideParams(), args["side"]))
    elif op == "set_impedance":
        station.set_impedance(with_values(ImpedanceParams(), args["params"]), args.get("dt"))
    elif op == "set_coupling":
        station.set_coupling(with_values(CouplingParams(), args["params"]), args["now_s"])
    elif op == "arm":
        station.arm(args["now_s"])
    elif op == "disarm":
        station.disarm(str(args["why"]), args["now_s"])
    else:
        raise ValueError(f"{op!r} is not a station operation ({', '.join(OPS)})")
    if journal is not None:
        journal.append((op, args))
