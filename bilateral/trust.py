"""What a station believes of what arrives: the door every peer sample passes before it is used.

A sample is hostile until bounded by physics. Every arriving sample is judged, in order:

1. **Lineage**: the sender's ``epoch`` (a number each station draws at start) and
   sequence. A new epoch is a restarted peer only when the current one has gone silent; an epoch
   superseded for a while is retired, so a replay of an earlier run is refused (``replayed``); a
   second live sender on the same key is refused (``foreign_epoch``); within an epoch the sequence
   grows (``out_of_order``) by no more than the fastest station could count since the last one
   (``seq_jump``), so one forged number cannot block the real samples.
2. **Physics**: each field within what the peer's rig can do (angle within
   the workspace, speed and acceleration within what its muscles can give, torques within twice
   what they can push), consistent with the previous sample (the angle moves as the velocity says,
   within the encoder's resolution), and the coupling fields consistent with the rest (a wave no
   larger than the port's velocity and torque make, energies that grow no faster than the port's
   largest power, a wall model inside the workspace).
3. **Freshness** (:class:`Freshness`): the sample's age by the sender's clock. A backlog
   delivered at once (after a stall or a partition) is stale and dropped. The clocks' offset is
   learnt from the two best paths seen, so one forged stamp cannot move it; when every sample looks
   stale yet their offset is steady for a second, a clock stepped (either station's) and the
   offset is re-learnt, which the station says in one line.

All three are one kernel, :func:`door_check`. Only a sample that passes all three reaches the delay
line and the station. Whatever passes is still only *plausible*; the station bounds what its
coupling makes of it at the actuator as well.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from .coupling import CODE as _CODES
from .kernels import Row, State, compiled_once, int_field, jitable, state_field
from .kernels import cmax as _max
from .kernels import cmin as _min
from .link import DelayLine, Received
from .sample import (
    FIELDS,
    I_COUPLING,
    I_E_IN,
    I_E_OUT,
    I_EPOCH,
    I_MODEL_K,
    I_MODEL_THETA,
    I_OMEGA,
    I_SEQ,
    I_T,
    I_TAU_HAT,
    I_TAU_R,
    I_THETA,
    I_WAVE,
    Sample,
    values,
)

if TYPE_CHECKING:
    from .config import SimConfig
    from .coupling import CouplingParams

#: The fastest a station runs (the CLI's limit): bounds how far a sequence may jump per second.
MAX_RATE_HZ = 1000.0
#: Samples further apart than this (sender's clock) are not checked against each other.
CONSISTENCY_GAP_S = 0.2
#: A current epoch silent this long may give way to a new one (a restarted peer).
EPOCH_SWITCH_S = 0.1
#: A superseded epoch is retired once its successor has been live this long.
EPOCH_RETIRE_S = 1.0
#: Epochs remembered as retired.
RETIRED = 16
WAVE_CODE, MMT_CODE = _CODES["wave"], _CODES["mmt"]


@dataclasses.dataclass(frozen=True)
class PeerLimits:
    """What the peer's rig can physically send (derived from the configuration, see :meth:`of`).

    Attributes:
        theta_max_rad: The workspace: the largest |angle| the peer's arm reaches.
        tau_max_nm: The largest torque its muscles push (|delta P| at the limit).
        omega_max_rad_s: Its terminal speed, its muscles and an equal external torque against the
            joint's damping.
        accel_max_rad_s2: Its largest acceleration, the same two torques on its inertia.
        quantum_rad: Its encoder's count.
        lag_s: Its velocity filter's time constant (the filtered velocity lags the true one).
        ref_rate_rad_s: The fastest a reference (the port's velocity) may move.
    """

    theta_max_rad: float
    tau_max_nm: float
    omega_max_rad_s: float
    accel_max_rad_s2: float
    quantum_rad: float
    lag_s: float
    ref_rate_rad_s: float

    @property
    def power_max_w(self) -> float:
        """The largest power through a coupling's port: twice the torque at the fastest reference."""
        return 2.0 * self.tau_max_nm * self.ref_rate_rad_s

    @classmethod
    def of(cls, config: SimConfig, side: str) -> PeerLimits:
        """The limits of the peer of ``side`` (the receiving station) under ``config``."""
        peer = "slave" if side == "master" else "master"
        nom = config.nominal
        tau = nom.tau_max_nm
        cutoff = (config.slave if peer == "slave" else config.master).velocity_cutoff_rad_s
        return cls(
            theta_max_rad=math.radians(config.watchdog.workspace_deg),
            tau_max_nm=tau,
            omega_max_rad_s=2.0 * tau / nom.c_nms,
            accel_max_rad_s2=2.0 * tau / nom.j_kgm2,
            quantum_rad=config.encoder_quantum(peer) or 2 * math.pi / 4096,
            lag_s=1.0 / cutoff,
            ref_rate_rad_s=math.radians(config.watchdog.max_ref_rate_deg_s),
        )


#: The reasons a sample is dropped, by their numbers in a kernel (0: accepted).
REASONS = (
    "",
    "replayed",
    "foreign_epoch",
    "out_of_order",
    "seq_jump",
    "implausible_theta",
    "implausible_omega",
    "implausible_torque",
    "implausible_wave",
    "implausible_model",
    "implausible_energy",
    "implausible_acceleration",
    "implausible_motion",
    "stale",
    "early",
)
(
    OK,
    R_REPLAYED,
    R_FOREIGN,
    R_ORDER,
    R_JUMP,
    R_THETA,
    R_OMEGA,
    R_TORQUE,
    R_WAVE,
    R_MODEL,
    R_ENERGY,
    R_ACCEL,
    R_MOTION,
    R_STALE,
    R_EARLY,
) = range(15)

# Freshness's state: the offset (whether there is one), the arrival by the sender's clock, the two
# lowest offsets, the last arrival (whether any), the stale streak (whether, since, lowest, highest),
# the early offset (whether), re-learnings, the last re-learning's step
(
    F_HAS_OFFSET,
    F_OFFSET,
    F_ARRIVAL,
    F_LO0,
    F_LO1,
    F_HAS_T,
    F_T_LAST,
    F_HAS_STREAK,
    F_SINCE,
    F_S_LO,
    F_S_HI,
    F_HAS_EARLY,
    F_EARLY,
    F_RELEARNED,
    F_STEP,
) = range(15)
N_FRESHNESS = 15


@jitable
def freshness_reset(s: State) -> None:
    """:meth:`Freshness.reset` on its state (the re-learnings stay counted)."""
    s[F_HAS_OFFSET], s[F_OFFSET], s[F_ARRIVAL] = 0.0, 0.0, 0.0
    s[F_LO0], s[F_LO1] = math.inf, math.inf
    s[F_HAS_T], s[F_HAS_STREAK], s[F_HAS_EARLY] = 0.0, 0.0, 0.0


@jitable
def _relearn(s: State, offset_s: float, old_s: float) -> float:
    s[F_LO0], s[F_LO1] = offset_s, offset_s
    s[F_STEP] = offset_s - old_s
    s[F_RELEARNED] += 1.0
    s[F_HAS_STREAK], s[F_HAS_EARLY] = 0.0, 0.0
    return offset_s


@jitable
def freshness_check(c: tuple[float, ...], s: State, sent_s: float, arrived_s: float) -> int:
    """:meth:`Freshness.check` on its constants (max_late_s, relax_per_s, relearn_s) and state:
    0 to accept, else :data:`R_STALE` or :data:`R_EARLY`."""
    max_late, relax, relearn_s = c[0], c[1], c[2]
    off = arrived_s - sent_s
    if s[F_HAS_T] != 0.0 and arrived_s > s[F_T_LAST]:
        up = relax * (arrived_s - s[F_T_LAST])
        s[F_LO0] += up
        s[F_LO1] += up
    s[F_HAS_T], s[F_T_LAST] = 1.0, arrived_s
    est = s[F_LO1] if math.isfinite(s[F_LO1]) else s[F_LO0]
    if not math.isfinite(est):  # the first sample: its offset is all there is to go by
        est = s[F_LO0] = off
    elif off - est < -max_late:  # from the future
        if s[F_HAS_EARLY] == 0.0 or abs(off - s[F_EARLY]) > max_late:
            s[F_HAS_EARLY], s[F_EARLY] = 1.0, off
            return R_EARLY
        est = _relearn(s, off, est)
    else:
        s[F_HAS_EARLY] = 0.0
        if off < s[F_LO0]:
            s[F_LO0], s[F_LO1] = off, s[F_LO0]
        elif off < s[F_LO1]:
            s[F_LO1] = off
        est = s[F_LO1] if math.isfinite(s[F_LO1]) else s[F_LO0]
        if off - est > max_late:
            if s[F_HAS_STREAK] == 0.0:
                s[F_HAS_STREAK], s[F_SINCE], s[F_S_LO], s[F_S_HI] = 1.0, arrived_s, off, off
            else:
                s[F_S_LO], s[F_S_HI] = _min(s[F_S_LO], off), _max(s[F_S_HI], off)
            if arrived_s - s[F_SINCE] < relearn_s or s[F_S_HI] - s[F_S_LO] > max_late:
                return R_STALE
            est = _relearn(s, s[F_S_LO], est)
        s[F_HAS_STREAK] = 0.0
    s[F_HAS_OFFSET], s[F_OFFSET] = 1.0, est
    s[F_ARRIVAL] = sent_s + est
    return OK


class Freshness:
    """A sample's age by the sender's clock, with the clocks' offset learnt and re-learnt.

    ``arrival - sent`` is the clocks' offset plus the path's latency. The offset estimate is the
    *second* lowest of these seen (both relaxing upward by ``relax_per_s``, so a drifting clock is
    followed): one sample stamped in the future cannot move it. A sample more than ``max_late_s``
    later than the estimate is ``stale``; one more than ``max_late_s`` earlier is ``early`` (a
    stamp from the future). Two early samples in a row at one offset are a clock that stepped
    (the sender's forward, or the receiver's back): the offset is re-learnt from them at once.
    Stale samples for ``relearn_s`` whose offsets stay within ``max_late_s`` of each other are no
    backlog (a backlog drains, its offsets fall by its length) but a clock that stepped the other
    way: the offset is re-learnt from them. :attr:`relearned` counts re-learnings, :attr:`step_s`
    says by how much the last one moved the offset. The judgement is :func:`freshness_check`.
    """

    def __init__(self, max_late_s: float, relax_per_s: float = 1e-3, relearn_s: float = 1.0) -> None:
        self.max_late_s = max_late_s
        self.relax_per_s = relax_per_s
        self.relearn_s = relearn_s
        self.c = (float(max_late_s), float(relax_per_s), float(relearn_s))
        self.s = [0.0] * N_FRESHNESS
        self.reset()

    relearned = int_field(F_RELEARNED)
    step_s = state_field(F_STEP)
    arrival_s = state_field(F_ARRIVAL)

    @property
    def offset_s(self) -> float | None:
        return float(self.s[F_OFFSET]) if self.s[F_HAS_OFFSET] != 0.0 else None

    def reset(self) -> None:
        """Forget the sender (a new peer)."""
        freshness_reset(self.s)

    def check(self, sent_s: float, arrived_s: float) -> str | None:
        """None to accept the sample (then :attr:`arrival_s` is when it would have arrived over the
        best path: its age by the sender's clock), else ``"stale"`` or ``"early"``."""
        r = freshness_check(self.c, self.s, sent_s, arrived_s)
        return REASONS[r] if r else None


# The door's state: the lineage (the epoch, whether there is one, the last sequence and arrival, the
# retired epochs' ring: count and head, the superseded epoch: whether, which, since when), the
# physics (whether there is a previous sample, its arrival, the previous pair's difference velocity:
# whether, which), the arrival the door passed on, and what happened that the station says in a line
# (a re-learnt offset, a restarted peer); then the retired ring, then the previous sample's values.
(
    D_EPOCH,
    D_HAS_EPOCH,
    D_LAST_SEQ,
    D_LAST_ARRIVAL,
    D_RET_N,
    D_RET_HEAD,
    D_HAS_PREVIOUS,
    D_PREVIOUS,
    D_PREVIOUS_T,
    D_HAS_PREV,
    D_PREV_ARRIVAL,
    D_HAS_RAW,
    D_RAW,
    D_ARRIVAL,
    D_EV_RELEARNT,
    D_EV_RESTART,
) = range(16)
D_RETIRED = 16
D_PREV = D_RETIRED + RETIRED
N_DOOR = D_PREV + 18
# the door's constants (the peer's limits, then the freshness margin)
DC_THETA, DC_TAU, DC_OMEGA, DC_ACCEL, DC_Q, DC_LAG, DC_REF_RATE, DC_POWER, DC_BUNCHING = range(9)


@jitable
def _retired(s: State, epoch: float) -> bool:
    for i in range(int(s[D_RET_N])):
        if s[D_RETIRED + (int(s[D_RET_HEAD]) + i) % RETIRED] == epoch:
            return True
    return False


@jitable
def _retire(s: State, epoch: float) -> None:
    n, head = int(s[D_RET_N]), int(s[D_RET_HEAD])
    if n < RETIRED:
        s[D_RETIRED + (head + n) % RETIRED] = epoch
        s[D_RET_N] = n + 1.0
    else:  # the oldest is forgotten
        s[D_RETIRED + head] = epoch
        s[D_RET_HEAD] = (head + 1) % RETIRED


@jitable
def _elapsed(c: tuple[float, ...], s: State, smp: Row, arrived_s: float) -> float:
    """Time since the previous sample by the sender's clock, but never more than the receiver
    saw pass plus the bunching a path allows: a forged stamp buys no slack."""
    return _min(smp[I_T] - s[D_PREV + I_T], _max(0.0, arrived_s - s[D_PREV_ARRIVAL]) + c[DC_BUNCHING])


@jitable
def _physics(c: tuple[float, ...], s: State, smp: Row, arrived_s: float, wave_b: float, k_max: float) -> int:
    """The physics' judgement: 0 if the peer's rig could have sent ``smp``, else the reason."""
    tau2 = 2.0 * c[DC_TAU]
    theta_max = c[DC_THETA]
    if abs(smp[I_THETA]) > theta_max:
        return R_THETA
    if abs(smp[I_OMEGA]) > c[DC_OMEGA]:
        return R_OMEGA
    if abs(smp[I_TAU_HAT]) > tau2 or abs(smp[I_TAU_R]) > tau2:
        return R_TORQUE
    if smp[I_COUPLING] == WAVE_CODE:
        # u = (b omega + tau)/sqrt(2b) and v = (b omega - tau)/sqrt(2b) at a port whose velocity
        # is within the reference's reach of the sensor's and whose torque is the estimate's or
        # the reflected one, plus what the muscles can add
        port = wave_b * (abs(smp[I_OMEGA]) + c[DC_REF_RATE]) + _max(abs(smp[I_TAU_HAT]), abs(smp[I_TAU_R]))
        if abs(smp[I_WAVE]) > (port + c[DC_TAU]) / math.sqrt(2.0 * wave_b):
            return R_WAVE
    if smp[I_COUPLING] == MMT_CODE and smp[I_MODEL_K] != 0.0:
        if abs(smp[I_MODEL_THETA]) > theta_max or abs(smp[I_MODEL_K]) > 2.0 * k_max:
            return R_MODEL
    if s[D_HAS_PREV] == 0.0 or smp[I_SEQ] <= s[D_PREV + I_SEQ]:
        return OK
    p = D_PREV
    dt = _elapsed(c, s, smp, arrived_s)
    # energies only grow, and by no more than the port's largest power in the time that passed
    # (a clock stepped back: the time the receiver saw)
    span = dt if dt > 0.0 else _max(0.0, arrived_s - s[D_PREV_ARRIVAL]) + c[DC_BUNCHING]
    for now, before in ((smp[I_E_IN], s[p + I_E_IN]), (smp[I_E_OUT], s[p + I_E_OUT])):
        if now < before or now - before > c[DC_POWER] * span + 1e-9:
            return R_ENERGY
    if not (0.0 < dt and dt <= CONSISTENCY_GAP_S):
        return OK  # a gap (or a clock step, which freshness judges): no motion to compare
    q = c[DC_Q]
    period = dt / (smp[I_SEQ] - s[p + I_SEQ])
    a = c[DC_ACCEL]
    om, p_om = smp[I_OMEGA], s[p + I_OMEGA]
    if abs(om - p_om) > a * dt + 2.0 * q / period:
        return R_ACCEL
    # the angle moves as fast as the (lagging, filtered) velocity says, plus what the arm can
    # gain meanwhile and a count either way
    speed = _max(abs(om), abs(p_om)) + a * (dt + c[DC_LAG])
    raw = (smp[I_THETA] - s[p + I_THETA]) / dt
    if abs(raw) > speed + 2.0 * q / dt:
        return R_MOTION
    if s[D_HAS_RAW] != 0.0 and abs(raw - s[D_RAW]) > a * dt + 4.0 * q / period:
        return R_MOTION  # the angle reverses faster than the arm can accelerate
    # (No bound on the jerk: a wall's impact reverses the acceleration within a tick, before any
    # estimate shows its force; a fake that alternates the angle at the loop's rate is therefore
    # held only to this acceleration bound, and at one count it is a real master's dither.)
    return OK


@jitable
def door_check(
    c: tuple[float, ...],
    fc: tuple[float, ...],
    s: State,
    fs: State,
    smp: Row,
    arrived_s: float,
    wave_b: float,
    k_max: float,
) -> int:
    """:meth:`Door.check` on the door's constants and state and its freshness': 0 to accept (then
    ``s[D_ARRIVAL]`` is the sample's arrival by the sender's clock), else the reason's number."""
    s[D_EV_RELEARNT] = s[D_EV_RESTART] = 0.0
    # the lineage
    epoch, seq = smp[I_EPOCH], smp[I_SEQ]
    new_epoch = False
    if s[D_HAS_EPOCH] == 0.0 or epoch != s[D_EPOCH]:
        if _retired(s, epoch):
            return R_REPLAYED
        if s[D_HAS_EPOCH] != 0.0 and arrived_s - s[D_LAST_ARRIVAL] < EPOCH_SWITCH_S:
            return R_FOREIGN
        new_epoch = True
    else:
        if seq <= s[D_LAST_SEQ]:
            return R_ORDER
        if seq - s[D_LAST_SEQ] > 1 + MAX_RATE_HZ * _max(0.0, arrived_s - s[D_LAST_ARRIVAL]) + 64:
            return R_JUMP
    if new_epoch:
        s[D_HAS_PREV], s[D_PREV_ARRIVAL], s[D_HAS_RAW] = 0.0, 0.0, 0.0
    reason = _physics(c, s, smp, arrived_s, wave_b, k_max)
    if reason != OK:
        return reason
    if new_epoch:
        freshness_reset(fs)
    relearned = fs[F_RELEARNED]
    reason = freshness_check(fc, fs, smp[I_T], arrived_s)
    if reason != OK:
        return reason
    if fs[F_RELEARNED] != relearned:
        s[D_EV_RELEARNT] = 1.0
    if new_epoch and s[D_HAS_EPOCH] != 0.0:
        s[D_EV_RESTART] = 1.0
    # commit the lineage
    if new_epoch:
        if s[D_HAS_EPOCH] != 0.0:
            s[D_HAS_PREVIOUS], s[D_PREVIOUS], s[D_PREVIOUS_T] = 1.0, s[D_EPOCH], arrived_s
        s[D_HAS_EPOCH], s[D_EPOCH] = 1.0, epoch
    elif s[D_HAS_PREVIOUS] != 0.0 and arrived_s - s[D_PREVIOUS_T] >= EPOCH_RETIRE_S:
        _retire(s, s[D_PREVIOUS])  # the successor has been live a while: a restart
        s[D_HAS_PREVIOUS] = 0.0
    s[D_LAST_SEQ], s[D_LAST_ARRIVAL] = seq, arrived_s
    # commit the physics
    p = D_PREV
    if s[D_HAS_PREV] != 0.0:
        dt = _elapsed(c, s, smp, arrived_s)
        if seq > s[p + I_SEQ] and 0.0 < dt and dt <= CONSISTENCY_GAP_S:
            s[D_HAS_RAW], s[D_RAW] = 1.0, (smp[I_THETA] - s[p + I_THETA]) / dt
        else:
            s[D_HAS_RAW] = 0.0
    else:
        s[D_HAS_RAW] = 0.0
    for i in range(18):
        s[p + i] = smp[i]
    s[D_HAS_PREV], s[D_PREV_ARRIVAL] = 1.0, arrived_s
    s[D_ARRIVAL] = _min(arrived_s, fs[F_ARRIVAL])
    return OK


class Door:
    """Lineage, physics and freshness of every arriving sample (see the module's docstring): the
    judgement is :func:`door_check`, on the constants ``c`` and the state ``s`` (the lineage's and
    the physics'), and :attr:`freshness`'.

    Args:
        limits: What the peer's rig can do.
        coupling: The receiving station's coupling parameters now (a wave is judged by its b).
        max_late_s: How late by the sender's clock a sample may be (the watchdog's margin).
    """

    def __init__(self, limits: PeerLimits, coupling: Callable[[], CouplingParams], max_late_s: float) -> None:
        self.limits = limits
        self.coupling = coupling
        lim = limits
        self.c = tuple(
            float(x)
            for x in (
                lim.theta_max_rad,
                lim.tau_max_nm,
                lim.omega_max_rad_s,
                lim.accel_max_rad_s2,
                lim.quantum_rad,
                lim.lag_s,
                lim.ref_rate_rad_s,
                lim.power_max_w,
                max_late_s,
            )
        )
        self.s = [0.0] * N_DOOR
        self.s[D_LAST_SEQ], self.s[D_LAST_ARRIVAL] = -1.0, -math.inf
        self.freshness = Freshness(max_late_s)
        self.events: list[str] = []  # one line each, for the station's log and status
        self._check: Callable[..., int] | None = None  # compiled (:meth:`compile`), or None: Python

    def compile(self) -> None:
        """Judge every sample from now on with :func:`door_check` compiled (the same verdicts to the
        bit); its states become float64 arrays, held where they were.

        Raises:
            RuntimeError: numba is not installed (or ``TELEOP_KERNELS=python``).
        """
        fn: Any = compiled_once(door_check)
        s: Any = np.array(self.s, dtype=np.float64)
        fs: Any = np.array(self.freshness.s, dtype=np.float64)
        self.s, self.freshness.s = s, fs
        fn(self.c, self.freshness.c, s.copy(), fs.copy(), np.zeros(len(FIELDS)), 0.0, 0.0, 0.0)  # (compiled now)
        self._check = fn

    arrival_s = state_field(D_ARRIVAL)

    @property
    def epoch(self) -> int | None:
        """The sender's epoch the door follows (None before the first sample)."""
        return int(self.s[D_EPOCH]) if self.s[D_HAS_EPOCH] != 0.0 else None

    def check(self, s: Sample, arrived_s: float) -> str | None:
        """None to accept ``s`` (then :attr:`arrival_s` is its arrival by the sender's clock), else
        the reason it is dropped (a counter's name)."""
        c = self.coupling()
        f = self.freshness
        if self._check is None:
            r = door_check(self.c, f.c, self.s, f.s, values(s), arrived_s, c.wave.b_nms_rad, c.mmt.k_max_nm_rad)
        else:  # (floats only: another type would compile another version)
            row = np.array(values(s), dtype=np.float64)
            b, k = float(c.wave.b_nms_rad), float(c.mmt.k_max_nm_rad)
            r = self._check(self.c, f.c, self.s, f.s, row, float(arrived_s), b, k)
        if r:
            return REASONS[r]
        self.say()
        return None

    def say(self) -> None:
        """The lines for what the last accepted sample showed (a re-learnt offset, a restart)."""
        if self.s[D_EV_RELEARNT] != 0.0:
            self.events.append(
                f"the peer's samples arrive {self.freshness.step_s * 1e3:+.0f} ms from where they did "
                "(a clock stepped, or the path changed): offset re-learnt"
            )
        if self.s[D_EV_RESTART] != 0.0:
            self.events.append("the peer restarted (a new epoch): following it")


class Receiver:
    """One direction's receiving end, the same in the simulator and over Zenoh: the door, then the
    emulated network (a :class:`bilateral.link.DelayLine`), then the newest released sample.

    Attributes:
        received: Samples accepted.
        drops: Samples dropped, by reason.
    """

    def __init__(self, line: DelayLine[Sample], door: Door) -> None:
        self.line = line
        self.door = door
        self.received = 0
        self.drops: collections.Counter[str] = collections.Counter()

    def accept(self, s: Sample, arrived_s: float) -> str | None:
        """Judge one arrival; a good one enters the delay line. The reason it was dropped, or None."""
        reason = self.door.check(s, arrived_s)
        if reason is not None:
            self.drops[reason] += 1
            return reason
        self.received += 1
        self.line.send(s, self.door.arrival_s)  # a sample that waited in a queue is as old as it is
        return None

    def latest(self) -> Received[Sample] | None:
        """The newest released sample (see :meth:`bilateral.link.DelayLine.latest`)."""
        return self.line.latest()
