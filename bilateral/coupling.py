"""How the two stations are coupled across the delayed link (docs/design.md, delay couplings).

One interface, four couplings, each in a master half and a slave half that the station code steps
every tick (the same in the lock-step simulator and over Zenoh):

* ``direct``: the paper's. The master reflects the received tau_hat_sd; the slave tracks the
  received theta_m.
* ``tdpa``: two-port time-domain passivity (Ryu & Preusche 2007, Artigas et al. 2010). Each side
  books the power at its port into cumulative input and output energy and sends its input; a
  passivity observer W = E_in(peer, delayed) - E_out(own) triggers a passivity controller when
  W < 0 (master: series damper on the reflected torque; slave: parallel conductance on the
  velocity reference). The slave's position reference is theta_m(t - D) plus the integral of what
  the PC changed, pulled back by a drift compensator paid only from surplus energy.
* ``wave``: wave variables (Niemeyer & Slotine) with impedance b, a first-order filter on
  received waves, a missing wave counted as zero, and a drift correction that may only dissipate.
* ``mmt``: model-mediated teleoperation. The slave fits a wall model (angle, stiffness) from its
  own estimate tau_hat_sd and theta_s and sends it; the master renders that model locally against
  its impedance filter (no delay in the operator's loop); model updates are phased in from an
  energy tank fed by the filter's own damping, so an update never injects energy. An
  unidentifiable stiffness (penetration of a few encoder counts) counts as the stiffest wall the
  master renders. In contact the slave pushes no harder than the force the operator is shown.

Ports, in the load convention of the observers (tau > 0 resists +theta): power entering the
channel at the master is ``tau_r * omega_m`` (tau_r: the torque the channel applies to the master,
omega_m: the master's port velocity); power leaving it at the slave is ``tau_s * omega_sd``
(tau_s = tau_hat_sd, omega_sd: the velocity reference the channel hands the slave). The master's
port velocity is its impedance filter's (the arm tracks the filter; the 4096-count encoder's
velocity is too noisy to carry b * omega), the sensor's where no filter runs.

Energies are in joules (N m rad) and travel in every sample.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

from .params import ConfigError, Params, choice, param

if TYPE_CHECKING:
    from .sample import Sample

COUPLINGS = ("direct", "tdpa", "wave", "mmt")
#: coupling name -> the code its samples carry (a peer running another coupling is detected)
CODE = {name: i for i, name in enumerate(COUPLINGS)}


@dataclasses.dataclass(frozen=True)
class TdpaParams(Params):
    """Time-domain passivity: which ports are observed, how hard the controllers may act."""

    ports: str = choice(
        "channel", ("channel", "ends"), doc="observe the channel's ports, or the operator's hand and the contact"
    )
    pc_limit: float = param(
        1.0,
        0,
        1,
        lo_open=True,
        unit="",
        doc="largest part of the port's force (master) or velocity (slave) a PC may take out "
        "in one tick: 1 = down to zero, so W never goes negative; below 1 the leftover "
        "is carried to the next tick. The PC's action is bounded by the signal itself: "
        "it shrinks toward zero, never spikes (omega -> 0 included)",
    )
    force_deadband_nm: float = param(
        0.08,
        0,
        10,
        unit="N m",
        doc="|tau_hat_sd| below this carries no energy: the books and the PCs ignore it "
        "(the observer's free-space error times the velocity is not energy, and "
        "spending it on PC action costs free-space tracking); the force itself is "
        "reflected as direct reflects it, so the approach is direct's",
    )
    drift_gain_per_s: float = param(
        10.0,
        0,
        100,
        unit="1/s",
        doc="drift compensator: pulls the slave's reference back to theta_m(t - D), paid only from surplus energy",
    )


@dataclasses.dataclass(frozen=True)
class WaveParams(Params):
    """Wave variables: impedance, filter on received waves, drift correction."""

    b_nms_rad: float = param(
        5.0,
        2.0,
        10.0,
        unit="N m s/rad",
        doc="wave impedance; below 2 the local loop tau_sd -> omega_sd -> observer "
        "diverges from 250 ms (design); above 10 the damper's loop through the "
        "master's filter, servo and encoder rings (measured: 10 quiet in every "
        "contact run at 0 and 100 ms, 15 sustains an oscillation on the stiff wall "
        "at 0 ms; a servo that tracked at once would put the edge at 5.5)",
    )
    filter_hz: float = param(
        5.0,
        0.0,
        100.0,
        lo_open=True,
        unit="Hz",
        doc="first-order low-pass on the waves the master receives (passive: it only "
        "absorbs); below half the control rate (wave_problems). Off was allowed and "
        "diverged at 100 ms",
    )
    drift_gain_per_s: float = param(
        2.0, 0, 100, unit="1/s", doc="drift correction toward theta_m(t - D), applied only where it dissipates"
    )
    max_offset_deg: float = param(
        3.0,
        0.1,
        20.0,
        unit="deg",
        doc="the slave's reference stays within this of theta_m(t - D): unbounded, the "
        "wave's drift let the slave swing past 30 deg (divergent) from 500 ms",
    )


@dataclasses.dataclass(frozen=True)
class MmtParams(Params):
    """Model-mediated teleoperation: the slave's wall fit, the master's rendering."""

    forgetting: float = param(
        0.9999,
        0.9,
        1.0,
        unit="",
        doc="RLS forgetting factor per tick (0.9999: ~20 s memory at 200 Hz: the hold "
        "excites the fit little, a short memory lets it wander)",
    )
    contact_on_nm: float = param(0.1, 0.01, 10, unit="N m", doc="|tau_hat_sd| above which the slave is in contact")
    contact_off_nm: float = param(0.05, 0.0, 10, unit="N m", doc="|tau_hat_sd| below which contact ends (hysteresis)")
    k_max_nm_rad: float = param(
        10000.0,
        1,
        1e6,
        unit="N m/rad",
        doc="stiffest wall the master renders, and how it renders a rigid one (teleop "
        "experiment zwidth, 27 s holds: every wall to 3000 N m/rad is stable at any "
        "damping to 2, 10000 with 2; the operator feels at most ~1100 of it)",
    )
    k_onset_nm_rad: float = param(
        10.0,
        0.1,
        1e4,
        unit="N m/rad",
        doc="the wall rendered from the slave's contact angle until its stiffness is "
        "identified: conservative, as stiff as the impedance filter's own spring (a "
        "few counts of a force-capped push read far stiffer than the wall is)",
    )
    probe_nm: float = param(
        0.3,
        0.0,
        10,
        unit="N m",
        doc="slave: how hard it may push a wall not yet identified, whatever the operator is "
        "shown (7 counts into the 28 N m/rad wall; a wall that gives less than one count "
        "under it is at least 195 N m/rad: rigid for this master)",
    )
    b_max_nms_rad: float = param(
        2.0,
        0,
        1e4,
        unit="N m s/rad",
        doc="most damping the master renders (the Z-width map's damping axis); a rigid "
        "wall, whose damping cannot be identified, is rendered with this much",
    )
    excursion_counts: int = param(
        4, 1, 1000, integer=True, unit="", doc="penetration (encoder counts) below which K_e is unidentifiable: rigid"
    )
    force_rate_nm_s: float = param(
        3.0,
        0.01,
        1e5,
        unit="N m/s",
        doc="master: fastest the rendered force changes (0.015 N m per 5 ms tick): a model "
        "that changes or appears moves the force without a jump, and slowly enough "
        "that a master that traveled on during the round trip is eased back out "
        "(the impedance filter's B_d sets how fast) rather than thrown",
    )
    force_margin_nm: float = param(
        0.05, 0, 10, unit="N m", doc="slave in contact: push at most the force shown to the operator (+ 10 %) + this"
    )
    tank_max_j: float = param(
        0.05,
        0,
        10,
        unit="J",
        doc="master: the most energy the rendered wall may give back beyond what the port put "
        "in, saved from the impedance filter's own damping",
    )

    def check(self) -> None:
        if self.contact_off_nm >= self.contact_on_nm:
            raise ConfigError(
                "contact_off_nm",
                f"{self.contact_off_nm!r} must be below contact_on_nm ({self.contact_on_nm!r}) for the hysteresis",
            )


@dataclasses.dataclass(frozen=True)
class CouplingParams(Params):
    """Which coupling joins the stations, and each one's parameters."""

    kind: str = choice("direct", COUPLINGS, doc="direct (the paper's), tdpa, wave or mmt")
    tdpa: TdpaParams = TdpaParams()
    wave: WaveParams = WaveParams()
    mmt: MmtParams = MmtParams()


#: The bounds :func:`coupling_problems` checks at a station's period, in words (shown with the value).
COUPLING_STABILITY = {
    "wave.filter_hz": "filter_hz < half the control rate",
}


def coupling_problems(params: CouplingParams, dt: float) -> list[tuple[str, str]]:
    """Why ``params`` cannot run at the period ``dt``: (dotted key, reason) pairs, none if it can.

    The wave filter is a first-order lag stepped exactly, ``v += (1 - exp(-2 pi f dt)) (v_in - v)``:
    passive for every f > 0 (its factor stays in (0, 1)), but a cutoff at or above half the control
    rate is no filter at that period, only the sampling's alias; the range cannot say which period
    a station runs at, so this does.
    """
    out: list[tuple[str, str]] = []
    nyquist = 0.5 / dt
    if params.kind == "wave" and params.wave.filter_hz >= nyquist:
        out.append(
            (
                "wave.filter_hz",
                f"{params.wave.filter_hz:g} Hz is not below half the control rate ({nyquist:g} Hz at {dt * 1e3:g} ms)",
            )
        )
    return out


class Energy:
    """One side's cumulative port energies and passivity bookkeeping [J]."""

    __slots__ = ("e_in_j", "e_out_j", "w_j", "pc_j", "peer_in_j")

    def __init__(self) -> None:
        self.e_in_j = self.e_out_j = self.w_j = self.pc_j = self.peer_in_j = 0.0

    def flow(self, p_in_w: float, dt: float) -> None:
        """Book ``p_in_w`` (power entering the channel at this port) for one tick."""
        if p_in_w > 0.0:
            self.e_in_j += p_in_w * dt
        else:
            self.e_out_j -= p_in_w * dt

    def observe(self, peer_in_j: float | None) -> float:
        """The passivity observer W = E_in(peer, newest received) - E_out(own) (+ what the PC
        dissipated where the observed port is not the one the PC acts on)."""
        if peer_in_j is not None and math.isfinite(peer_in_j) and peer_in_j >= self.peer_in_j:
            self.peer_in_j = peer_in_j  # energies only grow: an older or bad number changes nothing
        return self.peer_in_j - self.e_out_j

    def as_dict(self) -> dict[str, float]:
        return {"e_in_j": self.e_in_j, "e_out_j": self.e_out_j, "w_j": self.w_j, "pc_dissipated_j": self.pc_j}


def _fill(sample: Sample, name: str, e: Energy, wave: float) -> None:
    """What both halves put in every sample: the coupling, the port energies, the wave."""
    sample.coupling, sample.e_in_j, sample.e_out_j, sample.wave = CODE[name], e.e_in_j, e.e_out_j, wave


class MasterCoupling:
    """The master's half: the torque the channel applies to the master (tau_r, load convention).

    Args of :meth:`reflect`: the newest slave sample (None: none yet), whether it is new this
    tick, the watchdog's fade (0..1), the master's port angle and velocity, its own estimate
    tau_hat_md, the control period.
    """

    name = "direct"
    #: the port velocity is the impedance filter's (True) or the sensor's the samples carry (False)
    filter_port = True

    def __init__(self, params: CouplingParams, nominal_tau_max: float, rate_nm_s: float = math.inf) -> None:
        self.params = params
        self.energy = Energy()
        self.lim = nominal_tau_max
        self.rate = rate_nm_s
        self.wave = 0.0  # what this side sends in the sample's wave field
        self.tau_r = 0.0
        self.port_omega = 0.0
        self.pred: tuple[float, float, float, float] | None = None  # the port's step end (see reflect)
        self.model_k = 0.0  # the rendered wall model's stiffness (mmt)
        self.model_theta = 0.0  # and its angle

    def reflect(
        self,
        s: Sample | None,
        new: bool,
        fade: float,
        theta: float,
        omega: float,
        tau_md: float,
        dt: float,
        pred: tuple[float, float, float, float] | None = None,
    ) -> float:
        """tau_r this tick (``theta``, ``omega``: the master's port).

        ``pred``: where the port (the impedance filter's output) ends this step without a reflected
        torque, and how a reflected torque held over the step moves that end: (theta, omega,
        dtheta/dtau, domega/dtau). A coupling whose torque depends on the port (a wave's b omega,
        a wall model's spring) solves for the torque that obeys its law at the step's end: held
        over the step, the same law fed back explicitly diverges beyond a few N m s/rad or a few
        hundred N m/rad (the filter's 15 g m^2 at 5 ms); solved so, it is stable for any value.
        """
        self.port_omega = omega
        self.pred = pred
        return self._reflect(s, new, fade, theta, omega, tau_md, dt)

    def received_tau(self, s: Sample | None) -> float:
        if s is None:
            return 0.0
        return min(max(s.tau_hat_nm, -self.lim), self.lim)

    def bound(self, tau: float, dt: float) -> float:
        """``tau`` as the channel may reflect it: no more than the slave's muscles can push, and
        changing no faster than :attr:`rate` from the last reflected torque, whatever arrived
        (every coupling's torque passes here before its energy is booked)."""
        step = self.rate * dt
        last = self.tau_r
        return min(max(tau, last - step, -self.lim), last + step, self.lim)

    def carry(self, old: MasterCoupling) -> None:
        """Take over from ``old`` (a coupling switch): its energy accounts and its last torque."""
        self.energy = old.energy
        self.tau_r = old.tau_r

    def _reflect(
        self, s: Sample | None, new: bool, fade: float, theta: float, omega: float, tau_md: float, dt: float
    ) -> float:
        self.tau_r = tau = self.bound(self.received_tau(s) * fade, dt)
        self.energy.flow(tau * omega, dt)
        self.energy.w_j = self.energy.observe(s.e_in_j if s is not None else None)
        return tau

    def fill(self, sample: Sample) -> None:
        _fill(sample, self.name, self.energy, self.wave)
        sample.tau_r_nm = self.tau_r


class SlaveCoupling:
    """The slave's half: the (position, velocity) reference the channel hands the slave.

    :meth:`reference` is called only while the link is fresh (``s`` is the newest master sample);
    ``torque_window`` bounds the slave's command (mmt in contact), None: unbounded.
    """

    name = "direct"

    def __init__(self, params: CouplingParams, quantum_rad: float) -> None:
        self.params = params
        self.energy = Energy()
        self.wave = 0.0
        self.omega_sd = 0.0
        self.model = (0.0, 0.0)  # (theta_w, signed K): no contact model
        self.quantum = quantum_rad

    def _reference(
        self, s: Sample, new: bool, theta: float, omega: float, tau_s: float, dt: float
    ) -> tuple[float, float]:
        self.omega_sd = s.omega_rad_s
        self.energy.flow(-tau_s * s.omega_rad_s, dt)
        self.energy.w_j = self.energy.observe(s.e_in_j)
        return s.theta_rad, s.omega_rad_s

    def reference(
        self, s: Sample, new: bool, theta: float, omega: float, tau_s: float, dt: float
    ) -> tuple[float, float]:
        """(theta, omega) reference from the newest master sample ``s`` (``new``: first seen this
        tick); ``theta``, ``omega`` are the slave's own, ``tau_s`` its tau_hat_sd."""
        return self._reference(s, new, theta, omega, tau_s, dt)

    def carry(self, old: SlaveCoupling) -> None:
        """Take over from ``old`` (a coupling switch): its energy accounts."""
        self.energy = old.energy

    @property
    def port_omega(self) -> float:
        return self.omega_sd

    @property
    def model_k(self) -> float:
        return self.model[1]

    @property
    def model_theta(self) -> float:
        return self.model[0]

    def torque_window(self, theta: float, omega: float) -> tuple[float, float] | None:
        return None

    def fill(self, sample: Sample) -> None:
        _fill(sample, self.name, self.energy, self.wave)
        sample.model_theta_rad, sample.model_k_nm_rad = self.model


class _Drift:
    """theta_ref = theta_m(t - D) + offset; the offset integrates what the coupling changed in the
    velocity reference and decays at ``gain`` only as far as the surplus energy pays for it; it
    never exceeds ``limit`` (the slave stays within that of the master, whatever the energies say)."""

    __slots__ = ("gain", "offset", "limit", "clamped")

    def __init__(self, gain: float, limit_rad: float = math.inf) -> None:
        self.gain = gain
        self.offset = 0.0
        self.limit = limit_rad
        self.clamped = False

    def advance(self, w_sd: float, w_s: float, dt: float) -> float:
        """Integrate the change ``w_sd - w_s``; the velocity actually handed over: ``w_sd`` itself,
        or, where the limit holds, what it lets through (``clamped`` says which)."""
        want = self.offset + (w_sd - w_s) * dt
        new = min(max(want, -self.limit), self.limit)
        self.clamped = new != want
        if self.clamped:
            w_sd = w_s + (new - self.offset) / dt
        self.offset = new
        return w_sd

    def velocity(self, tau_s: float, surplus_j: float, dt: float) -> float:
        """The correction velocity this tick, bounded so its extra outflow tau_s*v*dt <= surplus."""
        v = -self.gain * self.offset
        cost = tau_s * v * dt  # energy it would take out of the channel at the slave port
        if cost > 0.0:
            v *= max(0.0, surplus_j) / cost if cost > surplus_j else 1.0
        return v


class TdpaMaster(MasterCoupling):
    """Passivity observer W_M = E_in,S(k - d_b) - E_out,M(k); when the reflection would take W_M
    below zero, a series damper tau_r <- tau_r + alpha omega takes out just the excess."""

    name = "tdpa"
    filter_port = False  # the slave's omega_sd starts from the omega_m this side sends: the same signal

    def _reflect(
        self, s: Sample | None, new: bool, fade: float, theta: float, omega: float, tau_md: float, dt: float
    ) -> float:
        p, e = self.params.tdpa, self.energy
        tau = self.bound(self.received_tau(s) * fade, dt)
        # the deadband is the energy books' and the PC's, not the operator's: below it the force
        # passes as direct's does (the approach is direct's), and carries no energy to account
        carried = 0.0 if abs(tau) < p.force_deadband_nm else tau
        ends = p.ports == "ends"
        w = e.observe(s.e_in_j if s is not None else None) + (e.pc_j if ends else 0.0)
        p_in = -tau_md * omega if ends else carried * omega  # the operator's power, or the channel's
        out = -p_in * dt if p_in < 0.0 else 0.0
        if w - out < 0.0 and omega != 0.0 and carried != 0.0:
            # the damper alpha = need / (dt omega^2), but its torque alpha*omega never beyond
            # pc_limit * |tau_r|: the reflection shrinks toward zero, it never spikes
            need = out - w
            alpha = min(need / (dt * omega * omega), p.pc_limit * abs(tau / omega))
            tau += alpha * omega
            e.pc_j += alpha * omega * omega * dt
            if not ends:
                p_in = tau * omega
        e.flow(p_in, dt)
        e.w_j = e.observe(None) + (e.pc_j if ends else 0.0)
        self.tau_r = tau
        return tau


class TdpaSlave(SlaveCoupling):
    """Passivity observer W_S = E_in,M(k - d_f) - E_out,S(k); a parallel conductance
    omega_sd <- omega_sd - beta tau_s takes out the excess; the drift compensator spends surplus."""

    name = "tdpa"

    def __init__(self, params: CouplingParams, quantum_rad: float) -> None:
        super().__init__(params, quantum_rad)
        self.drift = _Drift(params.tdpa.drift_gain_per_s)

    def _reference(
        self, s: Sample, new: bool, theta: float, omega: float, tau_s: float, dt: float
    ) -> tuple[float, float]:
        p, e, d = self.params.tdpa, self.energy, self.drift
        if abs(tau_s) < p.force_deadband_nm:
            tau_s = 0.0
        ends = p.ports == "ends"
        w = e.observe(s.e_in_j) + (e.pc_j if ends else 0.0)
        w_s = s.omega_rad_s
        base = tau_s * w_s * dt  # outflow at this port before any correction
        w_sd = w_s + d.velocity(tau_s, w - max(0.0, base), dt)
        p_out = tau_s * (omega if ends else w_sd)
        out = p_out * dt if p_out > 0.0 else 0.0
        if w - out < 0.0 and tau_s != 0.0 and w_sd != 0.0:
            beta = min((out - w) / (dt * tau_s * tau_s), p.pc_limit * abs(w_sd / tau_s))
            w_sd -= beta * tau_s
            e.pc_j += beta * tau_s * tau_s * dt
            if not ends:
                p_out = tau_s * w_sd
        e.flow(-p_out, dt)
        e.w_j = e.observe(None) + (e.pc_j if ends else 0.0)
        d.offset += (w_sd - w_s) * dt
        self.omega_sd = w_sd
        return s.theta_rad + d.offset, w_sd


def _smoothing(cutoff_hz: float, dt: float) -> float:
    """The first-order filter's step factor (1: no filter)."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt) if cutoff_hz > 0.0 else 1.0


class WaveMaster(MasterCoupling):
    """tau_r = b omega_m - sqrt(2b) v_m; sends u_m = sqrt(2b) omega_m - v_m.

    The port is the arm's: omega_m is the sensor's velocity, the one the samples carry, so the
    slave's velocity and its drift reference are the same signal (at the impedance filter's output
    the slave followed the filter, which the arm lags by degrees when the hand drives it: 12x
    direct's free-space tracking error). The damper b then closes through the filter, the servo
    and the encoder; ``b_nms_rad``'s range says where that loop stays quiet.
    """

    name = "wave"
    filter_port = False

    def __init__(self, params: CouplingParams, nominal_tau_max: float, rate_nm_s: float = math.inf) -> None:
        super().__init__(params, nominal_tau_max, rate_nm_s)
        self.v = 0.0  # filtered received wave

    def _reflect(
        self, s: Sample | None, new: bool, fade: float, theta: float, omega: float, tau_md: float, dt: float
    ) -> float:
        p = self.params.wave
        b, r = p.b_nms_rad, math.sqrt(2.0 * p.b_nms_rad)
        v_in = s.wave if (s is not None and new and s.coupling == CODE["wave"]) else 0.0  # missing: zero
        v_in *= fade
        self.v += _smoothing(p.filter_hz, dt) * (v_in - self.v)
        tau = self.bound(b * omega - r * self.v, dt)
        self.port_omega = omega
        self.wave = r * omega - self.v
        self.energy.flow(tau * omega, dt)
        self.energy.w_j = self.energy.observe(s.e_in_j if s is not None else None)
        self.tau_r = tau
        return tau


class WaveSlave(SlaveCoupling):
    """The slave's end of the wave channel, impedance-matched: a damper b at its port (port force
    b omega_p + tau_s), so a wave reaching it in free space is taken up, not reflected back to bounce
    with the round trip. omega_sd = (sqrt(2b) u_s - tau_s) / (2b); sends v_s = -tau_s / sqrt(2b)
    (free space: nothing; in contact: the force). Without the match (v_s = u_s - sqrt(2/b) tau_s)
    the stiff wall bounced from 100 ms. The received wave is not filtered here: the match takes up
    what a filter would (the master's filter stays), and a filter's lag, integrated open loop into
    the slave's reference, doubled the free-space tracking error."""

    name = "wave"

    def __init__(self, params: CouplingParams, quantum_rad: float) -> None:
        super().__init__(params, quantum_rad)
        self.drift = _Drift(params.wave.drift_gain_per_s, math.radians(params.wave.max_offset_deg))

    def _reference(
        self, s: Sample, new: bool, theta: float, omega: float, tau_s: float, dt: float
    ) -> tuple[float, float]:
        p, e = self.params.wave, self.energy
        b = p.b_nms_rad
        u = s.wave if (new and s.coupling == CODE["wave"]) else 0.0
        r = math.sqrt(2.0 * b)
        w_wave = (r * u - tau_s) / (2.0 * b)  # the matched port's velocity
        # the waves carry the channel's energy both ways: a drift correction spending the surplus
        # the observer sees would spend it twice, so here it may only dissipate; and the slave's
        # reference never strays beyond max_offset_deg from theta_m(t - D)
        w_sd = self.drift.advance(w_wave + self.drift.velocity(tau_s, 0.0, dt), s.omega_rad_s, dt)
        # the port's force consistent with the velocity handed over (b w_p + tau_s unless the drift
        # limit or correction changed it): the wave sent back carries exactly that, so the channel
        # stays lossless and only the slave's termination (its damper, its controller) acts
        tau_port = r * u - b * w_sd
        self.wave = u - math.sqrt(2.0 / b) * tau_port
        e.flow(-tau_port * w_sd, dt)
        e.w_j = e.observe(s.e_in_j)
        self.omega_sd = w_sd
        return s.theta_rad + self.drift.offset, w_sd


class MmtMaster(MasterCoupling):
    """Renders the slave's wall model (angle, stiffness, damping) against the master's port.

    The rendered force follows the model's force at the port, ``F* = K (theta - theta_w) + B omega``
    on the wall's side (0 off it), rising no faster than ``force_rate_nm_s``: a model that appears
    (the first report of a contact, at the slave's contact angle) or changes moves the force, never
    the model's parameters apart, so the force shown has no jump. It falls at once only where the
    port retreats (the wall then gives back no more than the model's own spring), else at the same
    rate. An energy tank keeps the wall passive whatever the model did: the port gets back no more
    energy than it put in since the contact began.
    """

    name = "mmt"

    def __init__(
        self, params: CouplingParams, nominal_tau_max: float, damping_nms_rad: float = 0.0, rate_nm_s: float = math.inf
    ) -> None:
        super().__init__(params, nominal_tau_max, rate_nm_s)
        self.k = self.b = 0.0  # the rendered model (signed k: the wall's side)
        self.theta_w = 0.0
        self.side = 1.0  # the side of the last wall modelled (a model of "no contact" keeps it)
        self.tank_j = 0.0  # energy the wall may give back: what the port put in, and the filter's damping
        self.damping = damping_nms_rad  # the impedance filter's own B_d: it dissipates B_d omega^2, the tank's income

    def _reflect(
        self, s: Sample | None, new: bool, fade: float, theta: float, omega: float, tau_md: float, dt: float
    ) -> float:
        p, e = self.params.mmt, self.energy
        if s is not None and s.coupling == CODE["mmt"] and math.isfinite(s.model_k_nm_rad + s.model_theta_rad):
            k = math.copysign(min(abs(s.model_k_nm_rad), p.k_max_nm_rad), s.model_k_nm_rad)
            self.k, self.theta_w, self.b = k, s.model_theta_rad, min(max(s.model_b_nms_rad, 0.0), p.b_max_nms_rad)
        if self.k != 0.0:
            self.side = 1.0 if self.k > 0.0 else -1.0
        side = self.side
        k = abs(self.k)
        # the model's force along the wall's normal, f = K pen + B w >= 0, at the step's end
        if self.pred is not None:
            th_end, w_end, s_th, s_w = self.pred
        else:
            th_end, w_end, s_th, s_w = theta, omega, 0.0, 0.0
        pen, w = (th_end - self.theta_w) * side, w_end * side
        f = 0.0
        if self.k != 0.0 and pen > 0.0:
            f = max(0.0, (k * pen + self.b * w) / (1.0 - k * s_th - self.b * s_w)) * fade
        # force-consistent: the force itself moves toward the model's, at most force_rate per second
        last = self.tau_r * side
        step = p.force_rate_nm_s * dt
        f = max(0.0, last + max(-step, min(step, f - last)))
        # passivity: the wall gives back (pushes a retreating port) no more than it took in, and the
        # filter's damping dissipated; where that runs out, the force falls at the same rate, the
        # tank borrowing at most tank_max_j (repaid by the damping): a contact generates no more
        moved = (th_end + s_th * f * side - theta) * side  # the port's travel this step, into the wall > 0
        work = f * moved
        if work < 0.0 and -work > self.tank_j + p.tank_max_j:
            f = max(f * max(0.0, self.tank_j + p.tank_max_j) / -work, last - step, 0.0)
            work = f * moved
        income = self.damping * w_end * w_end * dt  # what the filter's damper dissipated this step
        self.tank_j = min(p.tank_max_j, max(-p.tank_max_j, self.tank_j + work + income))
        tau = self.bound(side * f, dt)
        omega = w_end + s_w * tau if self.pred is not None else omega
        self.port_omega = omega
        self.model_k, self.model_theta = self.k, self.theta_w
        e.flow(tau * omega, dt)
        e.w_j = e.observe(s.e_in_j if s is not None else None)
        self.tau_r = tau
        return tau


#: The furthest a wall model's angle may lie before where the slave first felt the contact.
MODEL_REACH_RAD = math.radians(5.0)


class MmtSlave(SlaveCoupling):
    """Fits tau_hat_sd = K (theta_s - theta_c) + c + B omega_s by RLS while in contact (hysteresis on
    |tau_hat_sd|), and sends the wall model (angle where the fitted force is zero, stiffness signed
    by the wall's side, damping). A penetration of a few counts is unidentifiable: rigid, sent as
    the stiffest wall the master renders. In contact the slave pushes no harder than the force the
    operator is shown (+ 10 % + a margin), so a master that traveled on into a wall it did not know
    yet cannot drive the slave into it."""

    name = "mmt"

    def __init__(self, params: CouplingParams, quantum_rad: float, joint_k_nm_rad: float = 0.0) -> None:
        super().__init__(params, quantum_rad)
        self.contact = 0.0  # 0: none; +1/-1: the wall's side
        self.fitting = 0.0  # the fit runs (the estimate above its noise), on this side
        self.joint_k = joint_k_nm_rad
        self._reset_fit()
        self.tau_shown = 0.0
        self.model_b = 0.0

    def _reset_fit(self) -> None:
        self.p = [[1e4, 0.0, 0.0], [0.0, 1e4, 0.0], [0.0, 0.0, 1e2]]
        self.w = [0.0, 0.0, 0.0]  # tau = a x + c + d omega, x = theta - theta_onset
        self.th_lo = math.inf
        self.th_hi = -math.inf
        self.th_onset = 0.0
        self.force_max = 0.0  # the most force felt in this contact
        self.identified = False  # the model is a fit or rigid (not the onset's conservative one)

    def _reference(
        self, s: Sample, new: bool, theta: float, omega: float, tau_s: float, dt: float
    ) -> tuple[float, float]:
        p = self.params.mmt
        self.tau_shown = s.tau_r_nm if s.coupling == CODE["mmt"] and math.isfinite(s.tau_r_nm) else 0.0
        # the fit starts where the estimate first rises above its noise (the hysteresis' lower
        # threshold); contact is declared, and a model sent, only above the upper one
        if not self.fitting and abs(tau_s) > p.contact_off_nm:
            self.fitting = math.copysign(1.0, tau_s)
            self._reset_fit()
            self.th_onset = theta
        elif self.fitting and (abs(tau_s) < p.contact_off_nm or tau_s * self.fitting < 0.0):
            self.fitting = self.contact = 0.0
        if self.fitting and not self.contact and abs(tau_s) > p.contact_on_nm:
            self.contact = self.fitting
        if self.fitting:
            self._fit(theta, omega, tau_s, p.forgetting)
        if self.contact:
            self.model = self._model()
        else:
            self.model = (0.0, 0.0)
            self.model_b = 0.0
        self.omega_sd = s.omega_rad_s
        self.energy.flow(-tau_s * s.omega_rad_s, dt)
        self.energy.w_j = self.energy.observe(s.e_in_j)
        return s.theta_rad, s.omega_rad_s

    def _fit(self, theta: float, omega: float, tau: float, lam: float) -> None:
        self.th_lo, self.th_hi = min(self.th_lo, theta), max(self.th_hi, theta)
        self.force_max = max(self.force_max, abs(tau))
        phi = (theta - self.th_onset, 1.0, omega)  # centred: a well-conditioned regressor
        P, w = self.p, self.w
        g = [sum(P[i][j] * phi[j] for j in range(3)) for i in range(3)]
        den = lam + sum(phi[i] * g[i] for i in range(3))
        gain = [gi / den for gi in g]
        err = tau - sum(w[i] * phi[i] for i in range(3))
        self.w = [w[i] + gain[i] * err for i in range(3)]
        self.p = [[(P[i][j] - gain[i] * g[j]) / lam for j in range(3)] for i in range(3)]

    def _model(self) -> tuple[float, float]:
        p, side = self.params.mmt, self.contact
        a, c, d = self.w
        q = self.quantum
        deepest = self.th_hi if side > 0 else self.th_lo
        excursion = max(0.0, (deepest - self.th_onset) * side)
        force = abs(a * (deepest - self.th_onset) + c)  # the fitted force where the arm went deepest
        self.model_b = min(max(0.0, d * side), p.b_max_nms_rad)
        self.identified = True
        near = self.th_onset - side * MODEL_REACH_RAD
        if excursion >= p.excursion_counts * q and a * side > 0.0 and (self.th_onset - c / a - near) * side >= 0.0:
            k = min(abs(a), p.k_max_nm_rad)  # identified: the fitted line, zero where the wall is
            theta_w = self.th_onset - c / a
        else:
            # a few counts of penetration identify no stiffness: a wall that gives less than one count
            # under the probe's push is rigid, and rendered so where the arm stopped; else a
            # conservative wall from the contact angle, until the fit can tell
            self.model_b = 0.0
            if excursion < q and self.force_max >= p.probe_nm > 0.0:
                # rigid: the stiffest wall the master renders, with the damping that keeps it
                # quiet there (the Z-width map: 10000 N m/rad rings below 2 N m s/rad)
                k, self.model_b = p.k_max_nm_rad, p.b_max_nms_rad
                theta_w = deepest - side * force / k
            else:
                # (a line so flat that it crosses zero more than MODEL_REACH_RAD before where contact
                # was felt is no wall model either: a legitimate slave sent -15 rad here once, and a
                # clamped one rendered 2 N m/rad against 28 early in a contact)
                k, theta_w = p.k_onset_nm_rad, self.th_onset
                self.identified = False
        return theta_w, side * k

    def torque_window(self, theta: float, omega: float) -> tuple[float, float] | None:
        if not self.contact:
            return None
        p = self.params.mmt
        # at most the shown force (+ 10 % and a margin), at least enough to stay in contact (the
        # hysteresis would otherwise chatter) and to probe a wall not yet identified; and, once it
        # is identified, at least the shown force less a margin: in contact the slave's force
        # follows what the operator is shown, whatever its position error (friction held it short)
        shown = abs(self.tau_shown)
        probe = p.probe_nm if not self.identified else p.contact_on_nm
        most = self.joint_k * theta + self.contact * (max(1.1 * shown, probe) + p.force_margin_nm)
        if not self.identified or shown <= p.force_margin_nm:
            return (-math.inf, most) if self.contact > 0 else (most, math.inf)
        least = self.joint_k * theta + self.contact * (shown - p.force_margin_nm)
        return (least, most) if self.contact > 0 else (most, least)

    def fill(self, sample: Sample) -> None:
        super().fill(sample)
        sample.model_b_nms_rad = self.model_b


def make(params: CouplingParams, side: str, **kw: float) -> MasterCoupling | SlaveCoupling:
    """The ``side`` half of the coupling ``params.kind`` (keyword extras: see each half)."""
    if side == "master":
        lim, rate = kw.get("tau_max_nm", math.inf), kw.get("rate_nm_s", math.inf)
        if params.kind == "mmt":
            return MmtMaster(params, lim, kw.get("damping_nms_rad", 0.0), rate)
        return {"tdpa": TdpaMaster, "wave": WaveMaster}.get(params.kind, MasterCoupling)(params, lim, rate)
    q = kw.get("quantum_rad", 0.0)
    if params.kind == "mmt":
        return MmtSlave(params, q, kw.get("joint_k_nm_rad", 0.0))
    return {"tdpa": TdpaSlave, "wave": WaveSlave}.get(params.kind, SlaveCoupling)(params, q)
