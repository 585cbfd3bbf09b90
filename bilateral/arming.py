"""Arming: whether the two arms are coupled, one state machine per station (after dVRK's teleop
session: disabled -> aligning -> enabled).

::

               arm (both stations)            aligned (the slave judges)
    disarmed ───────────────────▶ aligning ─────────────────────────────▶ armed
        ▲                            │                                      │
        └──── disarm, not aligned ◀──┘                                      │
        └───────── disarm, the watchdog, the peer disarmed ◀────────────────┘

* ``disarmed``: the arms are not coupled. The slave holds where it is; the master shows the
  operator no force (its reflected torque fades to zero) and follows its own task.
* ``aligning``: the slave glides onto the master's angle (at the watchdog's resume speed); the
  operator is still shown no force. The slave arms once its reference has reached the master's and
  its arm is within ``align_deg`` of it; the master arms when the slave's samples say it did. Not
  aligned within ``align_timeout_s``: back to ``disarmed``, saying so.
* ``armed``: bilateral teleoperation; the reflected force fades in over the watchdog's fade time.

While armed a watchdog drops the station to ``disarmed`` with one reason: its valves' pressure
difference held at the limit (``saturation_s``: the verdict's "divergent" signal, live), its port
generating energy (the channel's passivity observer W falling by more than ``generated_j`` within
``window_s``: what an unstable coupling does), or the peer's samples saying it disarmed (each
station's samples carry its state, ``Sample.armed``). Re-arming is explicit: a new ``arm``.

A link loss is not a disarm: the stations' link watchdog already holds the slave and fades the
master's force (:mod:`bilateral.linkstate`), and they glide back when samples return. A restarted
peer starts disarmed, so its samples disarm this station too.

``mode = "auto"`` (the simulator's default, and the paper's rig) starts armed and never disarms:
every run, map and replay of a recording without arming stays what it was.

Pure: no clock, no I/O; the station passes the time and the signals in.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from typing import Any

from .params import Params, choice, param

DISARMED, ALIGNING, ARMED = "disarmed", "aligning", "armed"
STATES = (DISARMED, ALIGNING, ARMED)
#: Each state's number in the samples (``Sample.armed``) and the records.
CODE = {DISARMED: 0, ALIGNING: 1, ARMED: 2}

_KEPT = 64  # transitions kept for a publisher that has not taken them


@dataclasses.dataclass(frozen=True)
class ArmingParams(Params):
    """When the stations couple, and the watchdog that uncouples them."""

    mode: str = choice(
        "auto",
        ("auto", "explicit"),
        doc="auto: coupled from the start (the simulator); explicit: a station starts disarmed and "
        "couples on an arm request once aligned (the networked stations' default)",
    )
    align_deg: float = param(2.0, 0.05, 45, unit="deg", doc="the slave arms within this of the master's angle")
    align_timeout_s: float = param(
        20.0, 0.1, 600, unit="s", doc="aligning longer than this gives up (back to disarmed, saying why)"
    )
    saturation_s: float = param(
        0.5, 0.01, 60, unit="s", doc="watchdog: the valves' pressure difference held at its limit this long disarms"
    )
    generated_j: float = param(
        0.3,
        0.001,
        1e4,
        unit="J",
        doc="watchdog: energy the channel generates at this port within the window (the delay map's stable runs "
        "reach 0.066 J in 2 s, its divergent direct 2000 ms literal-wall runs 0.74 J)",
    )
    window_s: float = param(2.0, 0.05, 60, unit="s", doc="watchdog: the window of the energy test")


@dataclasses.dataclass(frozen=True)
class Transition:
    """One change of the arming state, and why."""

    src: str
    dst: str
    why: str
    t_s: float

    def as_dict(self) -> dict[str, Any]:
        """The body of the ``arming`` event."""
        return {"from": self.src, "to": self.dst, "why": self.why}


class ArmingMachine:
    """One station's arming state, its watchdog, and the transitions taken."""

    def __init__(self, params: ArmingParams) -> None:
        self.params = params
        self.transitions: collections.deque[Transition] = collections.deque(maxlen=_KEPT)
        self.state = ARMED if params.mode == "auto" else DISARMED
        self.why = "armed from the start (mode auto)" if self.state == ARMED else "started disarmed"
        self.entered_s = 0.0
        self.changes = 0  # transitions so far (a reader tells a newer status from an older one)
        self._saturated_s = 0.0
        self._w: collections.deque[tuple[float, float]] = collections.deque()  # (t, W): the window's maxima

    @property
    def code(self) -> int:
        return CODE[self.state]

    @property
    def armed(self) -> bool:
        return self.state == ARMED

    @property
    def auto(self) -> bool:
        return self.params.mode == "auto"

    def arm(self, now_s: float) -> None:
        """An arm request: ``disarmed`` -> ``aligning`` (already aligning or armed: nothing)."""
        if self.state == DISARMED:
            self._go(ALIGNING, "arm requested", now_s)

    def disarm(self, why: str, now_s: float) -> None:
        """Uncouple now (a request, a fault); nothing when already disarmed (or in mode auto)."""
        if self.state != DISARMED and not self.auto:
            self._go(DISARMED, why, now_s)

    def aligned(self, now_s: float, error_deg: float) -> None:
        """The slave's reference has reached the master's and the arm is ``error_deg`` off it."""
        if self.state == ALIGNING and abs(error_deg) <= self.params.align_deg:
            self._go(ARMED, f"aligned within {abs(error_deg):.2f} deg", now_s)

    def peer(self, code: int, now_s: float, peer_name: str, delay_s: float) -> None:
        """The peer's state as its newest fresh sample says (the master follows the slave's);
        ``delay_s`` is how old that sample may be (an aligning station waits that long, and one
        second more, for the peer's samples to say it heard the arm request too)."""
        if self.auto:
            return
        if code == CODE[DISARMED] and self.state != DISARMED:
            if self.state == ARMED or now_s - self.entered_s > delay_s + 1.0:
                self._go(DISARMED, f"the {peer_name} is disarmed", now_s)
        elif code == CODE[ARMED] and self.state == ALIGNING and peer_name == "slave":
            self._go(ARMED, "the slave aligned and armed", now_s)

    def watch(self, now_s: float, dt: float, delta_p_bar: float, dp_max_bar: float, w_j: float) -> None:
        """This tick's watchdog signals (only while armed, and never in mode auto)."""
        if self.auto:
            return
        if self.state == ALIGNING and now_s - self.entered_s > self.params.align_timeout_s:
            self._go(DISARMED, f"not aligned within {self.params.align_timeout_s:g} s", now_s)
            return
        if self.state != ARMED:
            return
        p = self.params
        self._saturated_s = self._saturated_s + dt if abs(delta_p_bar) >= 0.99 * dp_max_bar else 0.0
        if self._saturated_s >= p.saturation_s:
            self._go(DISARMED, f"pressure difference at its limit ({dp_max_bar:g} bar) for {p.saturation_s:g} s", now_s)
            return
        if math.isfinite(w_j):
            w = self._w  # the window's running maximum of W: a deque of decreasing values
            while w and w[-1][1] <= w_j:
                w.pop()
            w.append((now_s, w_j))
            while w[0][0] < now_s - p.window_s:
                w.popleft()
            top = w[0][1]
            if top - w_j > p.generated_j:
                self._go(
                    DISARMED,
                    f"the channel generated {top - w_j:.2f} J within {p.window_s:g} s (limit {p.generated_j:g})",
                    now_s,
                )

    def take(self) -> list[Transition]:
        """The transitions since the last call, oldest first."""
        out = list(self.transitions)
        self.transitions.clear()
        return out

    def _go(self, dst: str, why: str, now_s: float) -> None:
        self.transitions.append(Transition(self.state, dst, why, now_s))
        self.state, self.why, self.entered_s = dst, why, now_s
        self.changes += 1
        self._saturated_s = 0.0
        self._w.clear()
