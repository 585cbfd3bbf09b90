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


class LinkMachine:
    """The link's state (``waiting``/``ok``/``lost``), its trips and the transitions taken."""

    def __init__(self) -> None:
        self.transitions: collections.deque[Transition] = collections.deque(maxlen=_KEPT)
        self.reset()

    def reset(self) -> None:
        """Forget the peer: ``waiting``, no trips."""
        self.state = WAITING
        self.trips = 0
        self.joined = False  # this tick entered ``ok`` (or a rejoin was asked for)
        self._rejoin = False

    @property
    def ok(self) -> bool:
        return self.state == OK

    def sample(self, fresh: bool, now_s: float) -> bool:
        """This tick's verdict on the newest peer sample; returns ``fresh``. Sets :attr:`joined`
        when the link enters ``ok`` now (or :meth:`rejoin` asked for it)."""
        was_ok = self.state == OK
        if fresh:
            if not was_ok:
                self._go(OK, "fresh", now_s)
        elif was_ok:
            self._go(LOST, "stale", now_s)
        self.joined = fresh and (not was_ok or self._rejoin)
        self._rejoin = False
        return fresh

    def idle(self) -> None:
        """A tick with no peer sample at all (before the first one arrives): the state stays, and
        the next fresh sample is an entry."""
        self.joined = False
        self._rejoin = True

    def stall(self, now_s: float) -> None:
        """This station's own loop did not run for longer than the link timeout."""
        if self.state == OK:
            self._go(LOST, "stalled", now_s)

    def rejoin(self) -> None:
        """Treat the next fresh sample as an entry into ``ok`` (the slave glides onto it), e.g.
        after a change of coupling, whose reference may differ from the last one."""
        self._rejoin = True

    def take(self) -> list[Transition]:
        """The transitions since the last call, oldest first."""
        out = list(self.transitions)
        self.transitions.clear()
        return out

    def _go(self, dst: str, why: str, now_s: float) -> None:
        src = self.state
        if src == OK and dst == LOST:
            self.trips += 1
        self.state = dst
        self.transitions.append(Transition(src, dst, why, now_s, self.trips))
