"""The link as a station sees it: one state machine, the one owner of the link's state.

::

                 fresh sample                 stale sample, or this station stalled
    waiting ─────────────────────▶ ok ─────────────────────────────────────────────▶ lost
                                   ▲                                                  │
                                   └──────────────────── fresh sample ◀───────────────┘

* ``waiting``: no fresh sample from the peer yet (since start or :meth:`LinkMachine.reset`);
* ``ok``: the newest sample is fresh (inside its delay budget and the watchdog's margin);
* ``lost``: it was ``ok`` and no longer is, or this station's own loop stalled (what the peer sent
  meanwhile is not fresh). Every ``ok → lost`` counts one trip.

A station acts on the tick a transition happens, never on a guess: the slave glides its reference
from where it held onto the master's on every entry into ``ok`` (and when its coupling changes,
:meth:`LinkMachine.rejoin`); the master fades its reflected force in while ``ok`` and out otherwise,
and after its own stall glides its reference onto the task's. Each transition is kept (a bounded
queue) for whoever publishes events: the real-time station sends each one as an ``Event`` of kind
``link`` (docs/protocol.md); the simulator leaves them, and the queue forgets the oldest.

Pure: no clock, no I/O; the station passes the time in.
"""

from __future__ import annotations

import collections
import dataclasses
from typing import Any

from .kernels import State, jitable

WAITING, OK, LOST = "waiting", "ok", "lost"
STATES = (WAITING, OK, LOST)

#: transitions kept for a publisher that has not taken them (the oldest is forgotten)
_KEPT = 64


@dataclasses.dataclass(frozen=True)
class Transition:
    """One change of the link's state, and why."""

    src: str
    dst: str
    why: str  # "fresh", "stale" or "stalled"
    t_s: float  # the station's time
    trips: int  # ok -> lost transitions so far

    def as_dict(self) -> dict[str, Any]:
        """The body of the ``link`` event."""
        return {"from": self.src, "to": self.dst, "why": self.why, "trips": self.trips}


# the machine's state: its state's number (STATES' order), trips, joined, a rejoin asked for,
# and the transition this call took (its destination's number + 1 and the reason's; 0: none)
L_STATE, L_TRIPS, L_JOINED, L_REJOIN, L_MOVED, L_WHY = range(6)
L_WAITING, L_OK, L_LOST = 0.0, 1.0, 2.0
WHY = ("fresh", "stale", "stalled")


@jitable
def _go(s: State, dst: float, why: float) -> None:
    if s[L_STATE] == L_OK and dst == L_LOST:
        s[L_TRIPS] += 1.0
    s[L_STATE] = dst
    s[L_MOVED], s[L_WHY] = dst + 1.0, why


@jitable
def link_sample(s: State, fresh: bool) -> bool:
    """:meth:`LinkMachine.sample` on the machine's state; returns ``fresh``."""
    s[L_MOVED] = 0.0
    was_ok = s[L_STATE] == L_OK
    if fresh:
        if not was_ok:
            _go(s, L_OK, 0.0)
    elif was_ok:
        _go(s, L_LOST, 1.0)
    s[L_JOINED] = 1.0 if fresh and (not was_ok or s[L_REJOIN] != 0.0) else 0.0
    s[L_REJOIN] = 0.0
    return fresh


@jitable
def link_idle(s: State) -> None:
    """:meth:`LinkMachine.idle` on the machine's state."""
    s[L_MOVED] = 0.0
    s[L_JOINED] = 0.0
    s[L_REJOIN] = 1.0


class LinkMachine:
    """The link's state (``waiting``/``ok``/``lost``), its trips and the transitions taken.

    The machine is a kernel (:func:`link_sample`, :func:`link_idle`) on the state ``s``; this class
    keeps the transitions it reports, with their times, for a publisher."""

    def __init__(self) -> None:
        self.transitions: collections.deque[Transition] = collections.deque(maxlen=_KEPT)
        self.s = [0.0] * 6
        self.reset()

    def reset(self) -> None:
        """Forget the peer: ``waiting``, no trips."""
        s = self.s
        s[L_STATE], s[L_TRIPS], s[L_JOINED], s[L_REJOIN], s[L_MOVED] = L_WAITING, 0.0, 0.0, 0.0, 0.0

    @property
    def state(self) -> str:
        return STATES[int(self.s[L_STATE])]

    @property
    def trips(self) -> int:
        return int(self.s[L_TRIPS])

    @property
    def joined(self) -> bool:
        """This tick entered ``ok`` (or a rejoin was asked for)."""
        return self.s[L_JOINED] != 0.0

    @property
    def ok(self) -> bool:
        return self.s[L_STATE] == L_OK

    def sample(self, fresh: bool, now_s: float) -> bool:
        """This tick's verdict on the newest peer sample; returns ``fresh``. Sets :attr:`joined`
        when the link enters ``ok`` now (or :meth:`rejoin` asked for it)."""
        src = self.s[L_STATE]
        link_sample(self.s, fresh)
        self.keep(src, now_s)
        return fresh

    def keep(self, src: float, now_s: float) -> None:
        """Keep the transition the kernel just reported (if it did), from the state ``src``."""
        moved = self.s[L_MOVED]
        if moved != 0.0:
            why = WHY[int(self.s[L_WHY])]
            self.transitions.append(Transition(STATES[int(src)], STATES[int(moved) - 1], why, now_s, self.trips))

    def idle(self) -> None:
        """A tick with no peer sample at all (before the first one arrives): the state stays, and
        the next fresh sample is an entry."""
        link_idle(self.s)

    def stall(self, now_s: float) -> None:
        """This station's own loop did not run for longer than the link timeout."""
        if self.s[L_STATE] == L_OK:
            _go(self.s, L_LOST, 2.0)
            self.keep(L_OK, now_s)

    def rejoin(self) -> None:
        """Treat the next fresh sample as an entry into ``ok`` (the slave glides onto it), e.g.
        after a change of coupling, whose reference may differ from the last one."""
        self.s[L_REJOIN] = 1.0

    def take(self) -> list[Transition]:
        """The transitions since the last call, oldest first."""
        out = list(self.transitions)
        self.transitions.clear()
        return out
