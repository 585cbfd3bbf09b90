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

from .kernels import Row, State, jitable, state_field
from .kernels import cmax as _max
from .kernels import cmin as _min
from .params import ConfigError, Params, choice, param
from .sample import (
    I_COUPLING,
    I_E_IN,
    I_MODEL_B,
    I_MODEL_K,
    I_MODEL_THETA,
    I_OMEGA,
    I_TAU_HAT,
    I_TAU_R,
    I_THETA,
    I_WAVE,
    Sample,
    values,
)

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


# Each half is a kernel: a function of the half's constants (a tuple of floats), its state (a
# sequence of floats it updates: a list here, a float64 array in a compiled tick) and the newest
# peer sample as its wire values (:func:`bilateral.sample.values`). The classes below hold the two
# and call it; a compiled tick calls the same functions. min and max are written as CPython
# computes them (:func:`_max`, :func:`_min`: the first argument wins a tie and a NaN's place
# matters), sums left to right.

# Both halves' state begins with the energy accounts and the wave sent.
E_IN, E_OUT, E_W, E_PC, E_PEER, WAVE = range(6)
# the master's: the reflected torque, the port's velocity, the rendered model (mmt), the received
# wave's filter (wave), the model's parameters, side, tank and the filter's damping (mmt)
M_TAU_R, M_PORT, M_MODEL_K, M_MODEL_TH, M_V, M_K, M_B, M_THW, M_SIDE, M_TANK, M_DAMP = range(6, 17)
N_MASTER = 17
# the slave's: the velocity reference, the model sent (mmt), the drift's offset (tdpa, wave), and
# the wall fit (mmt): contact side, fitting side, the RLS covariance and weights, the excursion,
# the onset, the largest force, whether identified, the force shown, the model's damping
S_OMEGA_SD, S_MODEL_TH, S_MODEL_K, S_OFFSET, S_CONTACT, S_FITTING = range(6, 12)
S_P = 12  # 9 entries, row by row
S_W = 21  # 3 entries
S_TH_LO, S_TH_HI, S_ONSET, S_FMAX, S_IDENT, S_SHOWN, S_MODEL_B = range(24, 31)
N_SLAVE = 31
# the master's constants
MC_LIM, MC_RATE, MC_DEADBAND, MC_ENDS, MC_PCLIM, MC_B, MC_FHZ, MC_KMAX, MC_BMAX, MC_FRATE, MC_TANK = range(11)
# the slave's constants
(
    SC_Q,
    SC_JOINT_K,
    SC_DEADBAND,
    SC_ENDS,
    SC_PCLIM,
    SC_TDPA_GAIN,
    SC_B,
    SC_WAVE_GAIN,
    SC_WAVE_LIMIT,
    SC_FORGET,
    SC_ON,
    SC_OFF,
    SC_KMAX,
    SC_KONSET,
    SC_PROBE,
    SC_EXCURSION,
    SC_BMAX,
    SC_MARGIN,
) = range(18)
DIRECT, TDPA, WAVE_KIND, MMT = (CODE[k] for k in COUPLINGS)
#: A sample's wire values when there is none (a kernel is told ``has`` False with it).
NO_SAMPLE = (0.0,) * 18


@jitable
def flow(s: State, p_in_w: float, dt: float) -> None:
    """Book ``p_in_w`` (power entering the channel at this port) for one tick."""
    if p_in_w > 0.0:
        s[E_IN] += p_in_w * dt
    else:
        s[E_OUT] -= p_in_w * dt


@jitable
def observe(s: State, has: bool, peer_in_j: float) -> float:
    """The passivity observer W = E_in(peer, newest received) - E_out(own) (+ what the PC
    dissipated where the observed port is not the one the PC acts on). ``has``: a peer energy came."""
    if has and math.isfinite(peer_in_j) and peer_in_j >= s[E_PEER]:
        s[E_PEER] = peer_in_j  # energies only grow: an older or bad number changes nothing
    return s[E_PEER] - s[E_OUT]


@jitable
def _smoothing(cutoff_hz: float, dt: float) -> float:
    """The first-order filter's step factor (1: no filter)."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt) if cutoff_hz > 0.0 else 1.0


@jitable
def received_tau(c: tuple[float, ...], smp: Row, has: bool) -> float:
    """The slave's estimate as the master may reflect it: within what the slave's muscles push."""
    if not has:
        return 0.0
    lim = c[MC_LIM]
    return _min(_max(smp[I_TAU_HAT], -lim), lim)


@jitable
def bound(c: tuple[float, ...], s: State, tau: float, dt: float) -> float:
    """``tau`` as the channel may reflect it: no more than the slave's muscles can push, and
    changing no faster than the rate from the last reflected torque, whatever arrived (every
    coupling's torque passes here before its energy is booked)."""
    step = c[MC_RATE] * dt
    last = s[M_TAU_R]
    lim = c[MC_LIM]
    return _min(_min(_max(_max(tau, last - step), -lim), last + step), lim)


@jitable
def master_reflect(
    kind: int,
    c: tuple[float, ...],
    s: State,
    smp: Row,
    has: bool,
    new: bool,
    fade: float,
    theta: float,
    omega: float,
    tau_md: float,
    dt: float,
    has_pred: bool,
    pred_theta: float,
    pred_omega: float,
    pred_s_theta: float,
    pred_s_omega: float,
) -> float:
    """The master half's tau_r this tick (see :meth:`MasterCoupling.reflect`)."""
    s[M_PORT] = omega
    if kind == TDPA:
        tau = bound(c, s, received_tau(c, smp, has) * fade, dt)
        # the deadband is the energy books' and the PC's, not the operator's: below it the force
        # passes as direct's does (the approach is direct's), and carries no energy to account
        carried = 0.0 if abs(tau) < c[MC_DEADBAND] else tau
        ends = c[MC_ENDS] != 0.0
        w = observe(s, has, smp[I_E_IN]) + (s[E_PC] if ends else 0.0)
        p_in = -tau_md * omega if ends else carried * omega  # the operator's power, or the channel's
        out = -p_in * dt if p_in < 0.0 else 0.0
        if w - out < 0.0 and omega != 0.0 and carried != 0.0:
            # the damper alpha = need / (dt omega^2), but its torque alpha*omega never beyond
            # pc_limit * |tau_r|: the reflection shrinks toward zero, it never spikes
            need = out - w
            alpha = _min(need / (dt * omega * omega), c[MC_PCLIM] * abs(tau / omega))
            tau += alpha * omega
            s[E_PC] += alpha * omega * omega * dt
            if not ends:
                p_in = tau * omega
        flow(s, p_in, dt)
        s[E_W] = observe(s, False, 0.0) + (s[E_PC] if ends else 0.0)
        s[M_TAU_R] = tau
        return tau
    if kind == WAVE_KIND:
        b = c[MC_B]
        r = math.sqrt(2.0 * b)
        v_in = smp[I_WAVE] if (has and new and smp[I_COUPLING] == WAVE_KIND) else 0.0  # missing: zero
        v_in *= fade
        s[M_V] += _smoothing(c[MC_FHZ], dt) * (v_in - s[M_V])
        tau = bound(c, s, b * omega - r * s[M_V], dt)
        s[M_PORT] = omega
        s[WAVE] = r * omega - s[M_V]
        flow(s, tau * omega, dt)
        s[E_W] = observe(s, has, smp[I_E_IN])
        s[M_TAU_R] = tau
        return tau
    if kind == MMT:
        return _mmt_reflect(
            c, s, smp, has, fade, theta, omega, dt, has_pred, pred_theta, pred_omega, pred_s_theta, pred_s_omega
        )
    tau = bound(c, s, received_tau(c, smp, has) * fade, dt)
    s[M_TAU_R] = tau
    flow(s, tau * omega, dt)
    s[E_W] = observe(s, has, smp[I_E_IN])
    return tau


@jitable
def _mmt_reflect(
    c: tuple[float, ...],
    s: State,
    smp: Row,
    has: bool,
    fade: float,
    theta: float,
    omega: float,
    dt: float,
    has_pred: bool,
    pred_theta: float,
    pred_omega: float,
    pred_s_theta: float,
    pred_s_omega: float,
) -> float:
    """:class:`MmtMaster`'s law."""
    if has and smp[I_COUPLING] == MMT and math.isfinite(smp[I_MODEL_K] + smp[I_MODEL_THETA]):
        mk = smp[I_MODEL_K]
        s[M_K] = math.copysign(_min(abs(mk), c[MC_KMAX]), mk)
        s[M_THW] = smp[I_MODEL_THETA]
        s[M_B] = _min(_max(smp[I_MODEL_B], 0.0), c[MC_BMAX])
    if s[M_K] != 0.0:
        s[M_SIDE] = 1.0 if s[M_K] > 0.0 else -1.0
    side = s[M_SIDE]
    k = abs(s[M_K])
    b = s[M_B]
    # the model's force along the wall's normal, f = K pen + B w >= 0, at the step's end
    if has_pred:
        th_end, w_end, s_th, s_w = pred_theta, pred_omega, pred_s_theta, pred_s_omega
    else:
        th_end, w_end, s_th, s_w = theta, omega, 0.0, 0.0
    pen, w = (th_end - s[M_THW]) * side, w_end * side
    f = 0.0
    if s[M_K] != 0.0 and pen > 0.0:
        f = _max(0.0, (k * pen + b * w) / (1.0 - k * s_th - b * s_w)) * fade
    # force-consistent: the force itself moves toward the model's, at most force_rate per second
    last = s[M_TAU_R] * side
    step = c[MC_FRATE] * dt
    f = _max(0.0, last + _max(-step, _min(step, f - last)))
    # passivity: the wall gives back (pushes a retreating port) no more than it took in, and the
    # filter's damping dissipated; where that runs out, the force falls at the same rate, the
    # tank borrowing at most tank_max_j (repaid by the damping): a contact generates no more
    tank_max = c[MC_TANK]
    moved = (th_end + s_th * f * side - theta) * side  # the port's travel this step, into the wall > 0
    work = f * moved
    if work < 0.0 and -work > s[M_TANK] + tank_max:
        f = _max(_max(f * _max(0.0, s[M_TANK] + tank_max) / -work, last - step), 0.0)
        work = f * moved
    income = s[M_DAMP] * w_end * w_end * dt  # what the filter's damper dissipated this step
    s[M_TANK] = _min(tank_max, _max(-tank_max, s[M_TANK] + work + income))
    tau = bound(c, s, side * f, dt)
    omega = w_end + s_w * tau if has_pred else omega
    s[M_PORT] = omega
    s[M_MODEL_K], s[M_MODEL_TH] = s[M_K], s[M_THW]
    flow(s, tau * omega, dt)
    s[E_W] = observe(s, has, smp[I_E_IN])
    s[M_TAU_R] = tau
    return tau


@jitable
def _drift_velocity(gain: float, offset: float, tau_s: float, surplus_j: float, dt: float) -> float:
    """The drift correction's velocity this tick, bounded so its extra outflow tau_s v dt <= surplus."""
    v = -gain * offset
    cost = tau_s * v * dt  # energy it would take out of the channel at the slave port
    if cost > 0.0:
        v *= _max(0.0, surplus_j) / cost if cost > surplus_j else 1.0
    return v


@jitable
def slave_reference(
    kind: int,
    c: tuple[float, ...],
    s: State,
    smp: Row,
    new: bool,
    theta: float,
    omega: float,
    tau_s: float,
    dt: float,
) -> tuple[float, float]:
    """The slave half's (theta, omega) reference from the newest master sample (see
    :meth:`SlaveCoupling.reference`)."""
    if kind == TDPA:
        if abs(tau_s) < c[SC_DEADBAND]:
            tau_s = 0.0
        ends = c[SC_ENDS] != 0.0
        w = observe(s, True, smp[I_E_IN]) + (s[E_PC] if ends else 0.0)
        w_s = smp[I_OMEGA]
        base = tau_s * w_s * dt  # outflow at this port before any correction
        w_sd = w_s + _drift_velocity(c[SC_TDPA_GAIN], s[S_OFFSET], tau_s, w - _max(0.0, base), dt)
        p_out = tau_s * (omega if ends else w_sd)
        out = p_out * dt if p_out > 0.0 else 0.0
        if w - out < 0.0 and tau_s != 0.0 and w_sd != 0.0:
            beta = _min((out - w) / (dt * tau_s * tau_s), c[SC_PCLIM] * abs(w_sd / tau_s))
            w_sd -= beta * tau_s
            s[E_PC] += beta * tau_s * tau_s * dt
            if not ends:
                p_out = tau_s * w_sd
        flow(s, -p_out, dt)
        s[E_W] = observe(s, False, 0.0) + (s[E_PC] if ends else 0.0)
        s[S_OFFSET] += (w_sd - w_s) * dt
        s[S_OMEGA_SD] = w_sd
        return smp[I_THETA] + s[S_OFFSET], w_sd
    if kind == WAVE_KIND:
        b = c[SC_B]
        u = smp[I_WAVE] if (new and smp[I_COUPLING] == WAVE_KIND) else 0.0
        r = math.sqrt(2.0 * b)
        w_wave = (r * u - tau_s) / (2.0 * b)  # the matched port's velocity
        # the waves carry the channel's energy both ways: a drift correction spending the surplus
        # the observer sees would spend it twice, so here it may only dissipate; and the slave's
        # reference never strays beyond max_offset_deg from theta_m(t - D)
        offset = s[S_OFFSET]
        w_sd = w_wave + _drift_velocity(c[SC_WAVE_GAIN], offset, tau_s, 0.0, dt)
        limit = c[SC_WAVE_LIMIT]
        want = offset + (w_sd - smp[I_OMEGA]) * dt
        moved = _min(_max(want, -limit), limit)
        if moved != want:  # the limit holds: the velocity handed over is what it lets through
            w_sd = smp[I_OMEGA] + (moved - offset) / dt
        s[S_OFFSET] = moved
        # the port's force consistent with the velocity handed over (b w_p + tau_s unless the drift
        # limit or correction changed it): the wave sent back carries exactly that, so the channel
        # stays lossless and only the slave's termination (its damper, its controller) acts
        tau_port = r * u - b * w_sd
        s[WAVE] = u - math.sqrt(2.0 / b) * tau_port
        flow(s, -tau_port * w_sd, dt)
        s[E_W] = observe(s, True, smp[I_E_IN])
        s[S_OMEGA_SD] = w_sd
        return smp[I_THETA] + s[S_OFFSET], w_sd
    if kind == MMT:
        _mmt_track(c, s, smp, theta, omega, tau_s)
    s[S_OMEGA_SD] = smp[I_OMEGA]
    flow(s, -tau_s * smp[I_OMEGA], dt)
    s[E_W] = observe(s, True, smp[I_E_IN])
    return smp[I_THETA], smp[I_OMEGA]


@jitable
def _reset_fit(s: State) -> None:
    for i in range(9):
        s[S_P + i] = 0.0
    s[S_P + 0], s[S_P + 4], s[S_P + 8] = 1e4, 1e4, 1e2
    s[S_W], s[S_W + 1], s[S_W + 2] = 0.0, 0.0, 0.0  # tau = a x + c + d omega, x = theta - theta_onset
    s[S_TH_LO], s[S_TH_HI] = math.inf, -math.inf
    s[S_ONSET] = 0.0
    s[S_FMAX] = 0.0  # the most force felt in this contact
    s[S_IDENT] = 0.0  # the model is a fit or rigid (not the onset's conservative one)


@jitable
def _mmt_track(c: tuple[float, ...], s: State, smp: Row, theta: float, omega: float, tau_s: float) -> None:
    """:class:`MmtSlave`'s contact detection, fit and model (before the direct reference)."""
    tau_r = smp[I_TAU_R]
    s[S_SHOWN] = tau_r if smp[I_COUPLING] == MMT and math.isfinite(tau_r) else 0.0
    # the fit starts where the estimate first rises above its noise (the hysteresis' lower
    # threshold); contact is declared, and a model sent, only above the upper one
    if s[S_FITTING] == 0.0 and abs(tau_s) > c[SC_OFF]:
        s[S_FITTING] = math.copysign(1.0, tau_s)
        _reset_fit(s)
        s[S_ONSET] = theta
    elif s[S_FITTING] != 0.0 and (abs(tau_s) < c[SC_OFF] or tau_s * s[S_FITTING] < 0.0):
        s[S_FITTING] = s[S_CONTACT] = 0.0
    if s[S_FITTING] != 0.0 and s[S_CONTACT] == 0.0 and abs(tau_s) > c[SC_ON]:
        s[S_CONTACT] = s[S_FITTING]
    if s[S_FITTING] != 0.0:
        _fit(s, theta, omega, tau_s, c[SC_FORGET])
    if s[S_CONTACT] != 0.0:
        _model(c, s)
    else:
        s[S_MODEL_TH], s[S_MODEL_K] = 0.0, 0.0
        s[S_MODEL_B] = 0.0


@jitable
def _fit(s: State, theta: float, omega: float, tau: float, lam: float) -> None:
    """One recursive-least-squares step of the wall fit (sums left to right, as written)."""
    s[S_TH_LO], s[S_TH_HI] = _min(s[S_TH_LO], theta), _max(s[S_TH_HI], theta)
    s[S_FMAX] = _max(s[S_FMAX], abs(tau))
    phi0, phi1, phi2 = theta - s[S_ONSET], 1.0, omega  # centred: a well-conditioned regressor
    p = S_P
    g0 = 0.0 + s[p + 0] * phi0 + s[p + 1] * phi1 + s[p + 2] * phi2
    g1 = 0.0 + s[p + 3] * phi0 + s[p + 4] * phi1 + s[p + 5] * phi2
    g2 = 0.0 + s[p + 6] * phi0 + s[p + 7] * phi1 + s[p + 8] * phi2
    den = lam + (0.0 + phi0 * g0 + phi1 * g1 + phi2 * g2)
    k0, k1, k2 = g0 / den, g1 / den, g2 / den
    w = S_W
    err = tau - (0.0 + s[w] * phi0 + s[w + 1] * phi1 + s[w + 2] * phi2)
    s[w], s[w + 1], s[w + 2] = s[w] + k0 * err, s[w + 1] + k1 * err, s[w + 2] + k2 * err
    gain = (k0, k1, k2)
    g = (g0, g1, g2)
    for i in range(3):
        for j in range(3):
            s[p + 3 * i + j] = (s[p + 3 * i + j] - gain[i] * g[j]) / lam


@jitable
def _model(c: tuple[float, ...], s: State) -> None:
    """The wall model sent: (angle, signed stiffness) into the state, and its damping."""
    side = s[S_CONTACT]
    a, cc, d = s[S_W], s[S_W + 1], s[S_W + 2]
    q = c[SC_Q]
    onset = s[S_ONSET]
    deepest = s[S_TH_HI] if side > 0 else s[S_TH_LO]
    excursion = _max(0.0, (deepest - onset) * side)
    force = abs(a * (deepest - onset) + cc)  # the fitted force where the arm went deepest
    s[S_MODEL_B] = _min(_max(0.0, d * side), c[SC_BMAX])
    s[S_IDENT] = 1.0
    near = onset - side * MODEL_REACH_RAD
    if excursion >= c[SC_EXCURSION] * q and a * side > 0.0 and (onset - cc / a - near) * side >= 0.0:
        k = _min(abs(a), c[SC_KMAX])  # identified: the fitted line, zero where the wall is
        theta_w = onset - cc / a
    else:
        # a few counts of penetration identify no stiffness: a wall that gives less than one count
        # under the probe's push is rigid, and rendered so where the arm stopped; else a
        # conservative wall from the contact angle, until the fit can tell
        s[S_MODEL_B] = 0.0
        probe = c[SC_PROBE]
        if excursion < q and s[S_FMAX] >= probe and probe > 0.0:
            # rigid: the stiffest wall the master renders, with the damping that keeps it
            # quiet there (the Z-width map: 10000 N m/rad rings below 2 N m s/rad)
            k, s[S_MODEL_B] = c[SC_KMAX], c[SC_BMAX]
            theta_w = deepest - side * force / k
        else:
            # (a line so flat that it crosses zero more than MODEL_REACH_RAD before where contact
            # was felt is no wall model either: a legitimate slave sent -15 rad here once, and a
            # clamped one rendered 2 N m/rad against 28 early in a contact)
            k, theta_w = c[SC_KONSET], onset
            s[S_IDENT] = 0.0
    s[S_MODEL_TH], s[S_MODEL_K] = theta_w, side * k


@jitable
def slave_window(c: tuple[float, ...], s: State, theta: float) -> tuple[bool, float, float]:
    """(bounded, least, most) on the slave's command: :meth:`MmtSlave.torque_window`."""
    contact = s[S_CONTACT]
    if contact == 0.0:
        return False, -math.inf, math.inf
    # at most the shown force (+ 10 % and a margin), at least enough to stay in contact (the
    # hysteresis would otherwise chatter) and to probe a wall not yet identified; and, once it
    # is identified, at least the shown force less a margin: in contact the slave's force
    # follows what the operator is shown, whatever its position error (friction held it short)
    shown = abs(s[S_SHOWN])
    identified = s[S_IDENT] != 0.0
    probe = c[SC_PROBE] if not identified else c[SC_ON]
    margin = c[SC_MARGIN]
    most = c[SC_JOINT_K] * theta + contact * (_max(1.1 * shown, probe) + margin)
    if not identified or shown <= margin:
        return (True, -math.inf, most) if contact > 0 else (True, most, math.inf)
    least = c[SC_JOINT_K] * theta + contact * (shown - margin)
    return (True, least, most) if contact > 0 else (True, most, least)


#: The furthest a wall model's angle may lie before where the slave first felt the contact.
MODEL_REACH_RAD = math.radians(5.0)


class Energy:
    """One side's cumulative port energies and passivity bookkeeping [J]: a view of its half's state."""

    __slots__ = ("s",)

    def __init__(self, s: State | None = None) -> None:
        self.s = s if s is not None else [0.0] * 6

    e_in_j = state_field(E_IN)
    e_out_j = state_field(E_OUT)
    w_j = state_field(E_W)
    pc_j = state_field(E_PC)
    peer_in_j = state_field(E_PEER)

    def flow(self, p_in_w: float, dt: float) -> None:
        """Book ``p_in_w`` (power entering the channel at this port) for one tick."""
        flow(self.s, p_in_w, dt)

    def observe(self, peer_in_j: float | None) -> float:
        """The passivity observer (:func:`observe`); None: no peer energy this time."""
        return observe(self.s, peer_in_j is not None, peer_in_j if peer_in_j is not None else 0.0)

    def as_dict(self) -> dict[str, float]:
        return {"e_in_j": self.e_in_j, "e_out_j": self.e_out_j, "w_j": self.w_j, "pc_dissipated_j": self.pc_j}


class MasterCoupling:
    """The master's half: the torque the channel applies to the master (tau_r, load convention).

    Args of :meth:`reflect`: the newest slave sample (None: none yet), whether it is new this
    tick, the watchdog's fade (0..1), the master's port angle and velocity, its own estimate
    tau_hat_md, the control period. The law is :func:`master_reflect` on ``c`` and ``s``.
    """

    name = "direct"
    #: the port velocity is the impedance filter's (True) or the sensor's the samples carry (False)
    filter_port = True

    def __init__(
        self, params: CouplingParams, nominal_tau_max: float, rate_nm_s: float = math.inf, damping_nms_rad: float = 0.0
    ) -> None:
        self.params = params
        self.kind = CODE[self.name]
        t, w, m = params.tdpa, params.wave, params.mmt
        self.c = tuple(
            float(x)
            for x in (
                nominal_tau_max,
                rate_nm_s,
                t.force_deadband_nm,
                t.ports == "ends",
                t.pc_limit,
                w.b_nms_rad,
                w.filter_hz,
                m.k_max_nm_rad,
                m.b_max_nms_rad,
                m.force_rate_nm_s,
                m.tank_max_j,
            )
        )
        self.s = [0.0] * N_MASTER
        self.s[M_SIDE] = 1.0  # the side of the last wall modelled (a model of "no contact" keeps it)
        self.s[M_DAMP] = damping_nms_rad
        self.energy = Energy(self.s)
        self.pred: tuple[float, float, float, float] | None = None  # the port's step end (see reflect)

    lim = property(lambda self: self.c[MC_LIM])
    rate = property(lambda self: self.c[MC_RATE])
    wave = state_field(WAVE, "what this side sends in the sample's wave field")
    tau_r = state_field(M_TAU_R)
    port_omega = state_field(M_PORT)
    model_k = state_field(M_MODEL_K, "the rendered wall model's stiffness (mmt)")
    model_theta = state_field(M_MODEL_TH, "and its angle")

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
        self.pred = pred
        smp = values(s) if s is not None else NO_SAMPLE
        p0, p1, p2, p3 = pred if pred is not None else NO_SAMPLE[:4]
        return master_reflect(
            self.kind,
            self.c,
            self.s,
            smp,
            s is not None,
            new,
            fade,
            theta,
            omega,
            tau_md,
            dt,
            pred is not None,
            p0,
            p1,
            p2,
            p3,
        )

    def received_tau(self, s: Sample | None) -> float:
        return received_tau(self.c, values(s) if s is not None else NO_SAMPLE, s is not None)

    def bound(self, tau: float, dt: float) -> float:
        """``tau`` as the channel may reflect it (:func:`bound`)."""
        return bound(self.c, self.s, tau, dt)

    def carry(self, old: MasterCoupling) -> None:
        """Take over from ``old`` (a coupling switch): its energy accounts and its last torque."""
        self.s[E_IN : E_PEER + 1] = old.s[E_IN : E_PEER + 1]
        self.s[M_TAU_R] = old.s[M_TAU_R]

    def fill(self, sample: Sample) -> None:
        """What this half puts in every sample: the coupling, the port energies, the wave, tau_r."""
        s = self.s
        sample.coupling, sample.e_in_j, sample.e_out_j, sample.wave = self.kind, s[E_IN], s[E_OUT], s[WAVE]
        sample.tau_r_nm = s[M_TAU_R]


class SlaveCoupling:
    """The slave's half: the (position, velocity) reference the channel hands the slave.

    :meth:`reference` is called only while the link is fresh (``s`` is the newest master sample);
    ``torque_window`` bounds the slave's command (mmt in contact), None: unbounded. The law is
    :func:`slave_reference` on ``c`` and ``s``.
    """

    name = "direct"

    def __init__(self, params: CouplingParams, quantum_rad: float, joint_k_nm_rad: float = 0.0) -> None:
        self.params = params
        self.kind = CODE[self.name]
        t, w, m = params.tdpa, params.wave, params.mmt
        self.c = tuple(
            float(x)
            for x in (
                quantum_rad,
                joint_k_nm_rad,
                t.force_deadband_nm,
                t.ports == "ends",
                t.pc_limit,
                t.drift_gain_per_s,
                w.b_nms_rad,
                w.drift_gain_per_s,
                math.radians(w.max_offset_deg),
                m.forgetting,
                m.contact_on_nm,
                m.contact_off_nm,
                m.k_max_nm_rad,
                m.k_onset_nm_rad,
                m.probe_nm,
                m.excursion_counts,
                m.b_max_nms_rad,
                m.force_margin_nm,
            )
        )
        self.s = [0.0] * N_SLAVE
        _reset_fit(self.s)
        self.energy = Energy(self.s)
        self.quantum = quantum_rad

    wave = state_field(WAVE, "what this side sends in the sample's wave field")
    omega_sd = state_field(S_OMEGA_SD)
    port_omega = state_field(S_OMEGA_SD)
    model_k = state_field(S_MODEL_K)
    model_theta = state_field(S_MODEL_TH)

    @property
    def model(self) -> tuple[float, float]:
        """(theta_w, signed K): the wall model sent; (0, 0): none."""
        return float(self.s[S_MODEL_TH]), float(self.s[S_MODEL_K])

    def reference(
        self, s: Sample, new: bool, theta: float, omega: float, tau_s: float, dt: float
    ) -> tuple[float, float]:
        """(theta, omega) reference from the newest master sample ``s`` (``new``: first seen this
        tick); ``theta``, ``omega`` are the slave's own, ``tau_s`` its tau_hat_sd."""
        return slave_reference(self.kind, self.c, self.s, values(s), new, theta, omega, tau_s, dt)

    def carry(self, old: SlaveCoupling) -> None:
        """Take over from ``old`` (a coupling switch): its energy accounts."""
        self.s[E_IN : E_PEER + 1] = old.s[E_IN : E_PEER + 1]

    def torque_window(self, theta: float, omega: float) -> tuple[float, float] | None:
        bounded, lo, hi = slave_window(self.c, self.s, theta)
        return (lo, hi) if bounded else None

    def fill(self, sample: Sample) -> None:
        """What this half puts in every sample: the coupling, the port energies, the wave, the model."""
        s = self.s
        sample.coupling, sample.e_in_j, sample.e_out_j, sample.wave = self.kind, s[E_IN], s[E_OUT], s[WAVE]
        sample.model_theta_rad, sample.model_k_nm_rad = s[S_MODEL_TH], s[S_MODEL_K]
        if self.kind == MMT:
            sample.model_b_nms_rad = s[S_MODEL_B]


class TdpaMaster(MasterCoupling):
    """Passivity observer W_M = E_in,S(k - d_b) - E_out,M(k); when the reflection would take W_M
    below zero, a series damper tau_r <- tau_r + alpha omega takes out just the excess."""

    name = "tdpa"
    filter_port = False  # the slave's omega_sd starts from the omega_m this side sends: the same signal


class TdpaSlave(SlaveCoupling):
    """Passivity observer W_S = E_in,M(k - d_f) - E_out,S(k); a parallel conductance
    omega_sd <- omega_sd - beta tau_s takes out the excess; the drift compensator spends surplus
    (theta_ref = theta_m(t - D) + offset; the offset integrates what the PC changed in the velocity
    reference and decays at ``drift_gain_per_s`` only as far as the surplus energy pays for it)."""

    name = "tdpa"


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

    v = state_field(M_V, "the filtered received wave")


class WaveSlave(SlaveCoupling):
    """The slave's end of the wave channel, impedance-matched: a damper b at its port (port force
    b omega_p + tau_s), so a wave reaching it in free space is taken up, not reflected back to bounce
    with the round trip. omega_sd = (sqrt(2b) u_s - tau_s) / (2b); sends v_s = -tau_s / sqrt(2b)
    (free space: nothing; in contact: the force). Without the match (v_s = u_s - sqrt(2/b) tau_s)
    the stiff wall bounced from 100 ms. The received wave is not filtered here: the match takes up
    what a filter would (the master's filter stays), and a filter's lag, integrated open loop into
    the slave's reference, doubled the free-space tracking error."""

    name = "wave"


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
        super().__init__(params, nominal_tau_max, rate_nm_s, damping_nms_rad)

    k = state_field(M_K, "the rendered model's stiffness (signed: the wall's side)")
    b = state_field(M_B)
    theta_w = state_field(M_THW)
    side = state_field(M_SIDE, "the side of the last wall modelled (a model of 'no contact' keeps it)")
    tank_j = state_field(M_TANK, "energy the wall may give back: what the port put in, and the filter's damping")
    damping = state_field(M_DAMP, "the impedance filter's own B_d: it dissipates B_d omega^2, the tank's income")


class MmtSlave(SlaveCoupling):
    """Fits tau_hat_sd = K (theta_s - theta_c) + c + B omega_s by RLS while in contact (hysteresis on
    |tau_hat_sd|), and sends the wall model (angle where the fitted force is zero, stiffness signed
    by the wall's side, damping). A penetration of a few counts is unidentifiable: rigid, sent as
    the stiffest wall the master renders. In contact the slave pushes no harder than the force the
    operator is shown (+ 10 % + a margin), so a master that traveled on into a wall it did not know
    yet cannot drive the slave into it."""

    name = "mmt"

    def __init__(self, params: CouplingParams, quantum_rad: float, joint_k_nm_rad: float = 0.0) -> None:
        super().__init__(params, quantum_rad, joint_k_nm_rad)
        self.joint_k = joint_k_nm_rad

    contact = state_field(S_CONTACT, "0: none; +1/-1: the wall's side")
    fitting = state_field(S_FITTING, "the fit runs (the estimate above its noise), on this side")
    tau_shown = state_field(S_SHOWN)
    model_b = state_field(S_MODEL_B)
    th_onset = state_field(S_ONSET)
    force_max = state_field(S_FMAX)

    @property
    def identified(self) -> bool:
        """The model is a fit or rigid (not the onset's conservative one)."""
        return self.s[S_IDENT] != 0.0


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
