"""What a station believes of what arrives: the door every peer sample passes before it is used.

A sample is hostile until bounded by physics. Every arriving sample is judged, in order:

1. **Lineage** (:class:`Lineage`): the sender's ``epoch`` (a number each station draws at start) and
   sequence. A new epoch is a restarted peer only when the current one has gone silent; an epoch
   superseded for a while is retired, so a replay of an earlier run is refused (``replayed``); a
   second live sender on the same key is refused (``foreign_epoch``); within an epoch the sequence
   grows (``out_of_order``) by no more than the fastest station could count since the last one
   (``seq_jump``), so one forged number cannot block the real samples.
2. **Physics** (:class:`Plausibility`): each field within what the peer's rig can do (angle within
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

Only a sample that passes all three reaches the delay line and the station. Whatever passes is
still only *plausible*; the station bounds what its coupling makes of it at the actuator as well.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from .link import DelayLine, Received
from .sample import Sample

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
    says by how much the last one moved the offset.
    """

    def __init__(self, max_late_s: float, relax_per_s: float = 1e-3, relearn_s: float = 1.0) -> None:
        self.max_late_s = max_late_s
        self.relax_per_s = relax_per_s
        self.relearn_s = relearn_s
        self.relearned = 0
        self.step_s = 0.0
        self.reset()

    def reset(self) -> None:
        """Forget the sender (a new peer)."""
        self.offset_s: float | None = None
        self.arrival_s = 0.0
        self._lo = [math.inf, math.inf]
        self._t_last: float | None = None
        self._streak: list[float] | None = None  # [since, lowest offset, highest offset]
        self._early: float | None = None

    def _relearn(self, offset_s: float, old_s: float) -> float:
        self._lo = [offset_s, offset_s]
        self.step_s = offset_s - old_s
        self.relearned += 1
        self._streak = self._early = None
        return offset_s

    def check(self, sent_s: float, arrived_s: float) -> str | None:
        """None to accept the sample (then :attr:`arrival_s` is when it would have arrived over the
        best path: its age by the sender's clock), else ``"stale"`` or ``"early"``."""
        off = arrived_s - sent_s
        lo = self._lo
        if self._t_last is not None and arrived_s > self._t_last:
            up = self.relax_per_s * (arrived_s - self._t_last)
            lo[0] += up
            lo[1] += up
        self._t_last = arrived_s
        est = lo[1] if math.isfinite(lo[1]) else lo[0]
        if not math.isfinite(est):  # the first sample: its offset is all there is to go by
            est = lo[0] = off
        elif off - est < -self.max_late_s:  # from the future
            if self._early is None or abs(off - self._early) > self.max_late_s:
                self._early = off
                return "early"
            est = self._relearn(off, est)
        else:
            self._early = None
            if off < lo[0]:
                lo[0], lo[1] = off, lo[0]
            elif off < lo[1]:
                lo[1] = off
            est = lo[1] if math.isfinite(lo[1]) else lo[0]
            if off - est > self.max_late_s:
                s = self._streak
                if s is None:
                    s = self._streak = [arrived_s, off, off]
                else:
                    s[1], s[2] = min(s[1], off), max(s[2], off)
                if arrived_s - s[0] < self.relearn_s or s[2] - s[1] > self.max_late_s:
                    return "stale"
                est = self._relearn(s[1], est)
            self._streak = None
        self.offset_s = est
        self.arrival_s = sent_s + est
        return None


class Lineage:
    """The sender's epoch and sequence (see the module's docstring)."""

    def __init__(self) -> None:
        self.epoch: int | None = None
        self.last_seq = -1
        self.last_arrival = -math.inf
        self.retired: collections.deque[int] = collections.deque(maxlen=RETIRED)
        self._previous: tuple[int, float] | None = None  # (superseded epoch, when the current began)

    def judge(self, s: Sample, arrived_s: float) -> tuple[str | None, bool]:
        """(reason to drop or None, whether accepting starts a new epoch)."""
        if s.epoch != self.epoch:
            if s.epoch in self.retired:
                return "replayed", False
            if self.epoch is not None and arrived_s - self.last_arrival < EPOCH_SWITCH_S:
                return "foreign_epoch", False
            return None, True
        if s.seq <= self.last_seq:
            return "out_of_order", False
        if s.seq - self.last_seq > 1 + MAX_RATE_HZ * max(0.0, arrived_s - self.last_arrival) + 64:
            return "seq_jump", False
        return None, False

    def commit(self, s: Sample, arrived_s: float, new_epoch: bool) -> None:
        if new_epoch:
            if self.epoch is not None:
                self._previous = (self.epoch, arrived_s)
            self.epoch = s.epoch
        elif self._previous is not None and arrived_s - self._previous[1] >= EPOCH_RETIRE_S:
            self.retired.append(self._previous[0])  # the successor has been live a while: a restart
            self._previous = None
        self.last_seq = s.seq
        self.last_arrival = arrived_s


class Plausibility:
    """Each field within the peer's physics, and consistent with the previous sample."""

    def __init__(self, limits: PeerLimits, coupling: Callable[[], CouplingParams], bunching_s: float) -> None:
        self.limits = limits
        self.coupling = coupling
        self.bunching_s = bunching_s
        self.reset()

    def reset(self) -> None:
        self.prev: Sample | None = None
        self._prev_arrival = 0.0
        self._raw_prev: float | None = None  # the previous pair's difference velocity

    def _elapsed(self, s: Sample, arrived_s: float) -> float:
        """Time since the previous sample by the sender's clock, but never more than the receiver
        saw pass plus the bunching a path allows: a forged stamp buys no slack."""
        p = self.prev
        assert p is not None
        return min(s.t_s - p.t_s, max(0.0, arrived_s - self._prev_arrival) + self.bunching_s)

    def judge(self, s: Sample, arrived_s: float) -> str | None:
        """None if ``s`` is something the peer's rig could have sent, else the field at fault."""
        lim = self.limits
        tau2 = 2.0 * lim.tau_max_nm
        if abs(s.theta_rad) > lim.theta_max_rad:
            return "implausible_theta"
        if abs(s.omega_rad_s) > lim.omega_max_rad_s:
            return "implausible_omega"
        if abs(s.tau_hat_nm) > tau2 or abs(s.tau_r_nm) > tau2:
            return "implausible_torque"
        reason = self._coupling_fields(s)
        if reason is not None:
            return reason
        p = self.prev
        if p is None or s.seq <= p.seq:
            return None
        dt = self._elapsed(s, arrived_s)
        # energies only grow, and by no more than the port's largest power in the time that passed
        # (a clock stepped back: the time the receiver saw)
        span = dt if dt > 0.0 else max(0.0, arrived_s - self._prev_arrival) + self.bunching_s
        for now, before in ((s.e_in_j, p.e_in_j), (s.e_out_j, p.e_out_j)):
            if now < before or now - before > lim.power_max_w * span + 1e-9:
                return "implausible_energy"
        if not 0.0 < dt <= CONSISTENCY_GAP_S:
            return None  # a gap (or a clock step, which freshness judges): no motion to compare
        q = lim.quantum_rad
        period = dt / (s.seq - p.seq)
        a = lim.accel_max_rad_s2
        if abs(s.omega_rad_s - p.omega_rad_s) > a * dt + 2.0 * q / period:
            return "implausible_acceleration"
        # the angle moves as fast as the (lagging, filtered) velocity says, plus what the arm can
        # gain meanwhile and a count either way
        speed = max(abs(s.omega_rad_s), abs(p.omega_rad_s)) + a * (dt + lim.lag_s)
        raw = (s.theta_rad - p.theta_rad) / dt
        if abs(raw) > speed + 2.0 * q / dt:
            return "implausible_motion"
        if self._raw_prev is not None and abs(raw - self._raw_prev) > a * dt + 4.0 * q / period:
            return "implausible_motion"  # the angle reverses faster than the arm can accelerate
        # (No bound on the jerk: a wall's impact reverses the acceleration within a tick, before any
        # estimate shows its force; a fake that alternates the angle at the loop's rate is therefore
        # held only to this acceleration bound, and at one count it is a real master's dither.)
        return None

    def _coupling_fields(self, s: Sample) -> str | None:
        from .coupling import CODE  # (coupling imports nothing of this module)

        lim = self.limits
        c = self.coupling()
        if s.coupling == CODE["wave"]:
            b = c.wave.b_nms_rad
            # u = (b omega + tau)/sqrt(2b) and v = (b omega - tau)/sqrt(2b) at a port whose velocity
            # is within the reference's reach of the sensor's and whose torque is the estimate's or
            # the reflected one, plus what the muscles can add
            port = b * (abs(s.omega_rad_s) + lim.ref_rate_rad_s) + max(abs(s.tau_hat_nm), abs(s.tau_r_nm))
            if abs(s.wave) > (port + lim.tau_max_nm) / math.sqrt(2.0 * b):
                return "implausible_wave"
        if s.coupling == CODE["mmt"] and s.model_k_nm_rad != 0.0:
            if abs(s.model_theta_rad) > lim.theta_max_rad or abs(s.model_k_nm_rad) > 2.0 * c.mmt.k_max_nm_rad:
                return "implausible_model"
        return None

    def commit(self, s: Sample, arrived_s: float) -> None:
        p = self.prev
        dt = self._elapsed(s, arrived_s) if p is not None else 0.0
        self._raw_prev = (
            (s.theta_rad - p.theta_rad) / dt
            if p is not None and s.seq > p.seq and 0.0 < dt <= CONSISTENCY_GAP_S
            else None
        )
        self.prev = s
        self._prev_arrival = arrived_s


class Door:
    """Lineage, physics and freshness of every arriving sample (see the module's docstring).

    Args:
        limits: What the peer's rig can do.
        coupling: The receiving station's coupling parameters now (a wave is judged by its b).
        max_late_s: How late by the sender's clock a sample may be (the watchdog's margin).
    """

    def __init__(self, limits: PeerLimits, coupling: Callable[[], CouplingParams], max_late_s: float) -> None:
        self.lineage = Lineage()
        self.physics = Plausibility(limits, coupling, max_late_s)
        self.freshness = Freshness(max_late_s)
        self.events: list[str] = []  # one line each, for the station's log and status
        self.arrival_s = 0.0

    def check(self, s: Sample, arrived_s: float) -> str | None:
        """None to accept ``s`` (then :attr:`arrival_s` is its arrival by the sender's clock), else
        the reason it is dropped (a counter's name)."""
        reason, new_epoch = self.lineage.judge(s, arrived_s)
        if reason is not None:
            return reason
        if new_epoch:
            self.physics.reset()
        reason = self.physics.judge(s, arrived_s)
        if reason is not None:
            return reason
        fresh = self.freshness
        if new_epoch:
            fresh.reset()
        relearned = fresh.relearned
        reason = fresh.check(s.t_s, arrived_s)
        if reason is not None:
            return reason
        if fresh.relearned != relearned:
            self.events.append(
                f"the peer's samples arrive {fresh.step_s * 1e3:+.0f} ms from where they did "
                "(a clock stepped, or the path changed): offset re-learnt"
            )
        if new_epoch and self.lineage.epoch is not None:
            self.events.append("the peer restarted (a new epoch): following it")
        self.lineage.commit(s, arrived_s, new_epoch)
        self.physics.commit(s, arrived_s)
        self.arrival_s = min(arrived_s, fresh.arrival_s)
        return None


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
