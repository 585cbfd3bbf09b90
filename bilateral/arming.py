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

from .kernels import State, jitable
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


# the machine's state: its state's number (CODE), when it entered it, transitions so far, how long
# the valves have been saturated, the energy window's ring (its head and count), and the log of the
# transitions taken since the class last took them (how many, then per transition: from, to, the
# reason's number, the figure the reason gives; a station's tick may take up to three)
A_STATE, A_ENTERED, A_CHANGES, A_SAT, A_HEAD, A_COUNT, A_LOGGED = range(7)
A_LOG, LOG_KEPT = 7, 4
N_ARMING = A_LOG + 4 * LOG_KEPT
# its constants: mode auto (1.0) or explicit, align_deg, align_timeout_s, saturation_s, generated_j, window_s
AC_AUTO, AC_ALIGN, AC_TIMEOUT, AC_SAT, AC_GEN, AC_WINDOW = range(6)
# the reasons a kernel reports (the class words them; a request's own reason is the caller's)
W_ARM, W_ALIGNED, W_PEER, W_SLAVE_ARMED, W_TIMEOUT, W_SATURATED, W_GENERATED, W_GIVEN = range(8)
_DISARMED, _ALIGNING, _ARMED = 0.0, 1.0, 2.0


@jitable
def _go(s: State, dst: float, why: float, detail: float, now_s: float) -> None:
    n = int(s[A_LOGGED])
    if n < LOG_KEPT:
        i = A_LOG + 4 * n
        s[i], s[i + 1], s[i + 2], s[i + 3] = s[A_STATE], dst, why, detail
        s[A_LOGGED] = n + 1.0
    s[A_STATE], s[A_ENTERED] = dst, now_s
    s[A_CHANGES] += 1.0
    s[A_SAT] = 0.0
    s[A_HEAD], s[A_COUNT] = 0.0, 0.0  # the energy window starts again


@jitable
def arming_arm(s: State, now_s: float) -> None:
    """:meth:`ArmingMachine.arm` on the machine's state."""
    if s[A_STATE] == _DISARMED:
        _go(s, _ALIGNING, W_ARM, 0.0, now_s)


@jitable
def arming_peer(c: tuple[float, ...], s: State, code: float, now_s: float, from_slave: bool, delay_s: float) -> None:
    """:meth:`ArmingMachine.peer` on the machine's state (``from_slave``: the peer is the slave)."""
    if c[AC_AUTO] != 0.0:
        return
    st = s[A_STATE]
    if code == _DISARMED and st != _DISARMED:
        if st == _ARMED or now_s - s[A_ENTERED] > delay_s + 1.0:
            _go(s, _DISARMED, W_PEER, 0.0, now_s)
    elif code == _ARMED and st == _ALIGNING and from_slave:
        _go(s, _ARMED, W_SLAVE_ARMED, 0.0, now_s)


@jitable
def arming_aligned(c: tuple[float, ...], s: State, now_s: float, error_deg: float) -> None:
    """:meth:`ArmingMachine.aligned` on the machine's state."""
    if s[A_STATE] == _ALIGNING and abs(error_deg) <= c[AC_ALIGN]:
        _go(s, _ARMED, W_ALIGNED, abs(error_deg), now_s)


@jitable
def arming_watch(
    c: tuple[float, ...],
    s: State,
    wt: State,
    wv: State,
    now_s: float,
    dt: float,
    delta_p_bar: float,
    dp_max_bar: float,
    w_j: float,
) -> None:
    """:meth:`ArmingMachine.watch` on the machine's state; ``wt``, ``wv``: the ring of the energy
    window's running maxima (times, values), as long as the window holds ticks."""
    if c[AC_AUTO] != 0.0:
        return
    if s[A_STATE] == _ALIGNING and now_s - s[A_ENTERED] > c[AC_TIMEOUT]:
        _go(s, _DISARMED, W_TIMEOUT, 0.0, now_s)
        return
    if s[A_STATE] != _ARMED:
        return
    s[A_SAT] = s[A_SAT] + dt if abs(delta_p_bar) >= 0.99 * dp_max_bar else 0.0
    if s[A_SAT] >= c[AC_SAT]:
        _go(s, _DISARMED, W_SATURATED, 0.0, now_s)
        return
    if math.isfinite(w_j):
        # the window's running maximum of W: a ring of decreasing values
        cap = len(wt)
        head, count = int(s[A_HEAD]), int(s[A_COUNT])
        while count > 0 and wv[(head + count - 1) % cap] <= w_j:
            count -= 1
        i = (head + count) % cap
        wt[i], wv[i] = now_s, w_j
        count += 1
        while wt[head] < now_s - c[AC_WINDOW]:
            head = (head + 1) % cap
            count -= 1
        s[A_HEAD], s[A_COUNT] = float(head), float(count)
        top = wv[head]
        if top - w_j > c[AC_GEN]:
            _go(s, _DISARMED, W_GENERATED, top - w_j, now_s)


class ArmingMachine:
    """One station's arming state, its watchdog, and the transitions taken.

    The machine is a kernel (:func:`arming_peer`, :func:`arming_aligned`, :func:`arming_watch`) on
    the state ``s`` and the window's ring ``wt``, ``wv``; this class words the reasons it reports
    and keeps the transitions for a publisher."""

    def __init__(self, params: ArmingParams) -> None:
        self.params = params
        self.transitions: collections.deque[Transition] = collections.deque(maxlen=_KEPT)
        self.c = tuple(
            float(x)
            for x in (
                params.mode == "auto",
                params.align_deg,
                params.align_timeout_s,
                params.saturation_s,
                params.generated_j,
                params.window_s,
            )
        )
        self.s = [0.0] * N_ARMING
        self.s[A_STATE] = _ARMED if params.mode == "auto" else _DISARMED
        self.why = "armed from the start (mode auto)" if self.state == ARMED else "started disarmed"
        self.wt, self.wv = [0.0] * 64, [0.0] * 64  # (grown as the window fills: see room)

    @property
    def state(self) -> str:
        return STATES[int(self.s[A_STATE])]

    @property
    def entered_s(self) -> float:
        return float(self.s[A_ENTERED])

    @property
    def changes(self) -> int:
        """Transitions so far (a reader tells a newer status from an older one)."""
        return int(self.s[A_CHANGES])

    @property
    def code(self) -> int:
        return int(self.s[A_STATE])

    @property
    def armed(self) -> bool:
        return self.s[A_STATE] == _ARMED

    @property
    def auto(self) -> bool:
        return self.params.mode == "auto"

    def arm(self, now_s: float) -> None:
        """An arm request: ``disarmed`` -> ``aligning`` (already aligning or armed: nothing)."""
        arming_arm(self.s, now_s)
        self.keep(now_s)

    def disarm(self, why: str, now_s: float) -> None:
        """Uncouple now (a request, a fault); nothing when already disarmed (or in mode auto)."""
        if self.s[A_STATE] != _DISARMED and not self.auto:
            self._go(_DISARMED, W_GIVEN, now_s, why)

    def aligned(self, now_s: float, error_deg: float) -> None:
        """The slave's reference has reached the master's and the arm is ``error_deg`` off it."""
        arming_aligned(self.c, self.s, now_s, error_deg)
        self.keep(now_s)

    def peer(self, code: int, now_s: float, peer_name: str, delay_s: float) -> None:
        """The peer's state as its newest fresh sample says (the master follows the slave's);
        ``delay_s`` is how old that sample may be (an aligning station waits that long, and one
        second more, for the peer's samples to say it heard the arm request too)."""
        arming_peer(self.c, self.s, code, now_s, peer_name == "slave", delay_s)
        self.keep(now_s, peer_name)

    def watch(self, now_s: float, dt: float, delta_p_bar: float, dp_max_bar: float, w_j: float) -> None:
        """This tick's watchdog signals (only while armed, and never in mode auto)."""
        self.room()
        arming_watch(self.c, self.s, self.wt, self.wv, now_s, dt, delta_p_bar, dp_max_bar, w_j)
        self.keep(now_s, dp_max_bar=dp_max_bar)

    def room(self) -> None:
        """A full ring doubles (in order, head first) before the kernel pushes onto it."""
        cap, count = len(self.wt), int(self.s[A_COUNT])
        if count < cap:
            return
        head = int(self.s[A_HEAD])
        order = [(head + i) % cap for i in range(count)]
        self.wt = [self.wt[i] for i in order] + [0.0] * cap
        self.wv = [self.wv[i] for i in order] + [0.0] * cap
        self.s[A_HEAD] = 0.0

    def keep(self, now_s: float, peer_name: str = "", dp_max_bar: float = 0.0) -> None:
        """Word and keep the transitions the kernels logged (at ``now_s``), and empty the log."""
        s, p = self.s, self.params
        for k in range(int(s[A_LOGGED])):
            i = A_LOG + 4 * k
            src, dst, why, detail = s[i], s[i + 1], int(s[i + 2]), s[i + 3]
            words = {
                W_ARM: "arm requested",
                W_ALIGNED: f"aligned within {detail:.2f} deg",
                W_PEER: f"the {peer_name} is disarmed",
                W_SLAVE_ARMED: "the slave aligned and armed",
                W_TIMEOUT: f"not aligned within {p.align_timeout_s:g} s",
                W_SATURATED: f"pressure difference at its limit ({dp_max_bar:g} bar) for {p.saturation_s:g} s",
                W_GENERATED: f"the channel generated {detail:.2f} J within {p.window_s:g} s (limit {p.generated_j:g})",
            }[why]
            self._keep(src, dst, words, now_s)
        s[A_LOGGED] = 0.0

    def take(self) -> list[Transition]:
        """The transitions since the last call, oldest first."""
        out = list(self.transitions)
        self.transitions.clear()
        return out

    def _go(self, dst: float, why: int, now_s: float, words: str) -> None:
        self.keep(now_s)
        src = self.s[A_STATE]
        _go(self.s, dst, why, 0.0, now_s)
        self.s[A_LOGGED] = 0.0
        self._keep(src, dst, words, now_s)

    def _keep(self, src: float, dst: float, words: str, now_s: float) -> None:
        self.transitions.append(Transition(STATES[int(src)], STATES[int(dst)], words, now_s))
        self.why = words
