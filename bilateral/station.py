"""Master and slave station logic: one control tick from sensor reading to valve command.

This is the code every mode runs unchanged, through one driver (:mod:`bilateral.tick`): the
lock-step simulator with a simulated clock and an in-memory delay line, the networked stations with
a monotonic clock and a Zenoh link, replay with the recorded inputs. A station holds no clock and
does no I/O; it is told the time, handed the newest peer sample (or None), and returns a
:class:`StepOutput`: the pressure difference, the sample to send, and what the record keeps.

Each tick:
    encoder -> filtered velocity; measured pressures -> torque; all three observers step;
    reference (master: theta_d or the impedance filter's theta_mf; slave: the received theta_m
    itself, with its rate and acceleration from a state-variable filter) -> selected controller
    -> torque -> clamped delta P.

Watchdog: when the newest peer sample is older than its configured delay plus a
margin, the slave holds its last reference and the master fades the reflected torque to zero; when
samples return the slave glides back onto the live reference and the master fades back in.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np

from . import coupling as couplings
from . import kernels
from .arming import A_STATE, ALIGNING, DISARMED, ArmingMachine, ArmingParams, arming_aligned, arming_peer, arming_watch
from .controllers import CONTROLLERS, ControllerParams, Pid, fntsmc_step, make_controller, pid_step
from .coupling import (
    E_IN,
    E_OUT,
    E_PC,
    E_W,
    M_MODEL_K,
    M_MODEL_TH,
    M_PORT,
    M_TAU_R,
    S_MODEL_B,
    S_MODEL_K,
    S_MODEL_TH,
    S_OMEGA_SD,
    WAVE,
    master_reflect,
    slave_reference,
    slave_window,
)
from .filters import (
    ZACC,
    ZV,
    ZY,
    ImpedanceFilter,
    ReferenceFilter,
    SecondOrderZOH,
    VelocityEstimator,
    svf_step,
    velocity_step,
    zoh_predict,
    zoh_step,
)
from .kernels import Row, State, inlined, int_field, state_field
from .kernels import cmax as _max
from .kernels import cmin as _min
from .link import Received
from .linkstate import L_JOINED, L_OK, L_STATE, LinkMachine, link_idle, link_sample
from .linkstate import LOST as LINK_LOST
from .linkstate import OK as LINK_OK
from .model import NominalParams
from .observers import OBSERVERS, ObserverBank, ObserverParams, afob_stability, bank_recover, bank_step
from .params import Params, choice, param
from .sample import FIELDS as SAMPLE_FIELDS
from .sample import (
    I_ARMED,
    I_COUPLING,
    I_E_IN,
    I_E_OUT,
    I_ECHO_HOLD,
    I_ECHO_SEQ,
    I_EPOCH,
    I_MODEL_B,
    I_MODEL_K,
    I_MODEL_THETA,
    I_OMEGA,
    I_RX_OK,
    I_SEQ,
    I_T,
    I_TAU_HAT,
    I_TAU_R,
    I_THETA,
    I_WAVE,
    Sample,
)
from .sample import INT_FIELDS as SAMPLE_INT_FIELDS
from .sample import values as sample_values
from .scenarios import Reference, Scenario, zero_reference
from .trajectories import Glide, glide_start, glide_value, min_jerk


class StepOutput(NamedTuple):
    """What one tick of a station gives: the command, the sample to send, and the station's part of
    the record, by the record's field names (:data:`bilateral.record.FIELDS`; NaN: not applicable
    on this side)."""

    delta_p_bar: float  # commanded, clamped to the station's limit
    sample: Sample
    omega_rad_s: float
    ref_rad: float
    theta_d_rad: float
    tau_hat_nm: float
    est_afob_nm: float
    est_ndo_nm: float
    est_rtob_nm: float
    tau_cmd_nm: float
    peer_tau_nm: float
    fade: float
    rtt_s: float
    link_ok: float
    port_omega_rad_s: float
    e_in_j: float
    e_out_j: float
    w_j: float
    pc_j: float
    model_k_nm_rad: float
    model_theta_rad: float
    armed: int  # the arming state's code (bilateral.arming.CODE)


@dataclasses.dataclass(frozen=True)
class SideParams(Params):
    """Everything one station's control loop needs to know about its own side."""

    controller: str = choice("fntsmc", CONTROLLERS, doc="the law driving this arm")
    observer: str = choice("afob", OBSERVERS, doc="the estimate fed to the controller (and reflected)")
    gains: ControllerParams = ControllerParams()
    observers: ObserverParams = ObserverParams()
    velocity_cutoff_rad_s: float = param(
        200.0,
        0,
        1e5,
        lo_open=True,
        unit="rad/s",
        doc="low-pass on the encoder difference: smooths 4096-count steps, lag 5 ms",
    )


@dataclasses.dataclass(frozen=True)
class ImpedanceParams(Params):
    """Impedance filter of eq. 23 in joint space (paper's M_d, B_d, K_d at a 0.1 m lever)."""

    j_d: float = param(0.015, 0, 100, lo_open=True, unit="kg m^2", doc="1.5 kg at 0.1 m, paper Sec. IV", live="j_d")
    b_d: float = param(2.5, 0, 1e4, unit="N m s/rad", doc="0.25 N s/mm at 0.1 m, paper Sec. IV", live="b_d")
    k_d: float = param(10.0, 0, 1e5, lo_open=True, unit="N m/rad", doc="1 N/mm at 0.1 m, paper Sec. IV", live="k_d")


@dataclasses.dataclass(frozen=True)
class ReferenceFilterParams(Params):
    """The slave's reference: the received theta_m, its derivatives from a state-variable filter.

    The position reference is never filtered (a critically damped filter at 40 rad/s lags it by
    2/40 s = 50 ms, which triples the tracking error); only theta'_sd and theta''_sd come from it.
    """

    omega_rad_s: float = param(
        40.0, 0, 1e4, lo_open=True, unit="rad/s", doc="bandwidth of the filter giving theta'_sd, theta''_sd"
    )
    velocity: str = choice(
        "filter",
        ("filter", "received"),
        doc="theta'_sd from the filter, or the master's sent omega_m (an option to compare)",
    )


@dataclasses.dataclass(frozen=True)
class WatchdogParams(Params):
    """Link supervision: how old the peer's newest sample may be, and how the stations resume."""

    timeout_margin_s: float = param(0.1, 0.001, 60, unit="s", doc="allowed sample age beyond the configured delay")
    fade_s: float = param(0.2, 0.001, 60, unit="s", doc="master: reflected torque fades out/in over this time")
    resume_rate_deg_s: float = param(
        20.0, 0.01, 1e4, unit="deg/s", doc="slave: glide speed back onto the live reference"
    )
    resume_margin_s: float = param(
        0.02,
        0.001,
        60,
        unit="s",
        doc="after a loss, the age a sample may have to resume the link: a live "
        "one, not the tail of a backlog (the loop's phase plus transport)",
    )
    workspace_deg: float = param(
        90.0,
        1,
        180,
        unit="deg",
        doc="largest |angle| a peer may report (the rig's range); beyond it a sample is dropped",
    )
    max_ref_rate_deg_s: float = param(
        180.0,
        1,
        1e4,
        unit="deg/s",
        doc="fastest either station's position reference may move, whatever "
        "arrives (3x the free-space chirp's peak speed)",
    )
    reflect_rate_nm_s: float = param(
        100.0,
        0.1,
        1e5,
        unit="N m/s",
        doc="master: fastest the torque the channel reflects may change, whatever "
        "arrives (0.5 N m per 5 ms tick; the AFOB's estimate moves at most "
        "0.013, the NDO's 0.10 per tick in contact)",
    )


def side_problems(side: SideParams, nominal: NominalParams, dt: float) -> list[tuple[str, str]]:
    """Why ``side`` cannot run at the period ``dt``: (dotted key, reason) pairs, none if it can.

    Every value is inside its range by construction; this adds what the range cannot say: the
    AFOB's stability at this period (:func:`bilateral.observers.afob_stability`), and a law or an
    observer that cannot even be built with these values (an overflow, say).
    """
    out = [(f"observers.afob.{k}", why) for k, why in afob_stability(side.observers.afob, dt)]
    try:
        make_controller(side.controller, side.gains, nominal)
        ObserverBank(side.observers, nominal, 2 * math.pi / 4096)
    except (ArithmeticError, ValueError) as err:
        out.append(
            (f"gains.{side.controller}", f"cannot build the law with these values ({type(err).__name__}: {err})")
        )
    return out


_RING = 4096  # sent-time ring for RTT: covers 4 s of delay at 1 kHz
HANDOVER_S = 0.5  # bumpless transfer when laws or gains change at run time

# A station's tick is a kernel (:func:`master_step`, :func:`slave_step`) over the station's own
# state (``T_*``), its constants (``K_*``) and its parts' constants and states, each part's as its
# own kernel keeps it. The classes below hold all of them, do the operations between ticks, and
# turn the kernel's numbers into a StepOutput and a Sample; a compiled tick calls the same kernels.
(
    T_THETA,
    T_OMEGA,
    T_TAU_MEAS,
    T_TAU_HAT,
    T_TAU_CMD,
    T_DP,
    T_REF0,
    T_REF1,
    T_REF2,
    T_STARTED_REF,
    T_HANDOVER,
    T_HO_KNOWN,
    T_HO_OFFSET,
    T_HO_ELAPSED,
    T_THETA_D,
    T_FADE,
    T_PEER_TAU,
    T_RESETS,
    T_CATCH_UPS,
    T_REF_LIMITED,
    T_WINDOW,
    T_WIN_LO,
    T_WIN_HI,
    T_SEQ,
    T_RTT,
    T_CLOCK_OFFSET,
    T_OFFSET_RTT,
    T_OFFSET_AT,
    T_PEER_SEQ,
    T_PEER_COUPLING,
    T_PEER_RX_OK,
    T_PEER_RELEASED,
    T_STARTED,
    T_RESUME,
    T_T0,
    T_IMPEDANCE,
    T_TAU_SD,
    T_HELD,
    T_HAS_HELD,
) = range(39)
N_STATION = 39
# the station's constants
(
    K_WC,
    K_KTAU,
    K_OBSERVER,
    K_LAW,
    K_COUPLING,
    K_THETA_MAX,
    K_MAX_RATE,
    K_QUANTUM,
    K_TIMEOUT,
    K_RESUME,
    K_FADE_S,
    K_TAU_MAX,
    K_DP_MAX,
    K_EPOCH,
    K_FILTER_PORT,
    K_CATCH_UP,
    K_RECEIVED,
) = range(17)
# the parts' constants and states, in the tuples a tick kernel takes
(P_AFOB, P_NDO, P_KF, P_RTOB, P_LAW, P_COUPLING, P_ARMING, P_FILTER) = range(8)
(
    X_STATION,
    X_VEL,
    X_AFOB,
    X_NDO,
    X_KF,
    X_RTOB,
    X_EST,
    X_LAW,
    X_COUPLING,
    X_LINK,
    X_ARMING,
    X_WT,
    X_WV,
    X_SENT_SEQ,
    X_SENT_T,
    X_FILTER,
    X_GLIDE,
) = range(17)
# what the tick's output row holds, after the command (StepOutput's fields from omega on)
N_OUT = 20
LAW_SMC, LAW_PID = 0, 1
N_LAW_CONSTS = 14  # (FNTSMC's)


@inlined
def _sense(kc: Any, pc: Any, xs: Any, theta: float, p1: float, p2: float, dt: float) -> None:
    st, est = xs[X_STATION], xs[X_EST]
    st[T_THETA] = theta
    omega = velocity_step(kc[K_WC], xs[X_VEL], theta, dt)
    st[T_OMEGA] = omega
    tau = 0.5 * kc[K_KTAU] * (p1 - p2)
    st[T_TAU_MEAS] = tau
    a, n, kf, r = pc[P_AFOB], pc[P_NDO], pc[P_KF], pc[P_RTOB]
    bank_step(a, xs[X_AFOB], n, xs[X_NDO], kf, xs[X_KF], r, xs[X_RTOB], est, theta, omega, tau, dt)
    if not math.isfinite(est[0] + est[1] + est[2]):  # NaN and inf propagate
        st[T_RESETS] += bank_recover(a, xs[X_AFOB], xs[X_NDO], kf, xs[X_KF], xs[X_RTOB], est)
    st[T_TAU_HAT] = est[int(kc[K_OBSERVER])]


@inlined
def _link(
    kc: Any, xs: Any, smp: Row, has: bool, arrived_s: float, released_s: float, budget_s: float, now_s: float
) -> bool:
    """The link state and RTT from the newest peer sample; True while the link is fresh."""
    ls = xs[X_LINK]
    if not has:
        link_idle(ls)
        return False
    st = xs[X_STATION]
    seq = smp[I_SEQ]
    if seq != st[T_PEER_SEQ]:
        st[T_PEER_SEQ] = seq
        st[T_PEER_COUPLING] = smp[I_COUPLING]
        st[T_PEER_RELEASED] = released_s
        st[T_PEER_RX_OK] = 1.0 if smp[I_RX_OK] == 1 else 0.0
        e = smp[I_ECHO_SEQ]
        sent_seq = xs[X_SENT_SEQ]
        i = int(e) % _RING
        if e >= 0 and sent_seq[i] == e:
            sent = xs[X_SENT_T][i]
            rtt = now_s - sent - smp[I_ECHO_HOLD]
            if rtt >= 0.0:  # (a clock that stepped back gives none)
                st[T_RTT] = rtt
                if rtt <= st[T_OFFSET_RTT] or now_s - st[T_OFFSET_AT] > 2.0:
                    # the peer took this station's sample in at s.t_s - hold on its clock, and
                    # this station's clock read sent + rtt/2 then (a symmetric path)
                    st[T_CLOCK_OFFSET] = (smp[I_T] - smp[I_ECHO_HOLD]) - (sent + 0.5 * rtt)
                    st[T_OFFSET_RTT], st[T_OFFSET_AT] = rtt, now_s
    # resuming after a loss takes a live sample (not the tail of a backlog): a tighter margin
    margin = kc[K_TIMEOUT] if ls[L_STATE] == L_OK else kc[K_RESUME]
    age = now_s - arrived_s
    fresh = -margin <= age and age <= budget_s + margin  # (arrived "later": a clock stepped)
    return link_sample(ls, fresh)


@inlined
def _limit(kc: Any, st: State, target: float, rate: float, step: float) -> tuple[float, float]:
    """The position reference moves at most ``step`` from where it was and stays inside the
    workspace, whatever was asked (its rate is held to the cap too); counts the ticks it had to."""
    last = st[T_REF0]
    lim = kc[K_THETA_MAX]
    if st[T_STARTED_REF] != 0.0:
        lo, hi = _max(last - step, -lim), _min(last + step, lim)
    else:
        lo, hi = -lim, lim
    out = _min(_max(target, lo), hi)
    if out != target:
        st[T_REF_LIMITED] += 1.0
        cap = kc[K_MAX_RATE]
        rate = _min(_max(rate, -cap), cap)
    return out, rate


@inlined
def _actuate(kc: Any, pc: Any, xs: Any, ref: float, rate: float, acc: float, dt: float) -> float:
    st = xs[X_STATION]
    st[T_REF0], st[T_REF1], st[T_REF2] = ref, rate, acc
    st[T_STARTED_REF] = 1.0
    law = xs[X_LAW]
    theta, omega = st[T_THETA], st[T_OMEGA]
    if int(kc[K_LAW]) == LAW_PID:
        tau = pid_step(pc[P_LAW], law, theta, omega, ref, rate, dt)
    else:
        tau = fntsmc_step(pc[P_LAW], law, theta, omega, ref, rate, acc, st[T_TAU_HAT])
    if tau != tau:  # a law must never hand NaN to the valves
        tau = 0.0
        law[0] = 0.0
    if st[T_HANDOVER] != 0.0:
        if st[T_HO_KNOWN] == 0.0:  # from the torque the valves applied, not an unclamped command
            lim = kc[K_TAU_MAX]
            st[T_HO_OFFSET] = _min(_max(st[T_TAU_CMD], -lim), lim) - tau
            st[T_HO_KNOWN] = 1.0
        offset, elapsed = st[T_HO_OFFSET], st[T_HO_ELAPSED]
        w = 1.0 - min_jerk(elapsed / HANDOVER_S)[0]
        tau += offset * w
        if w > 0.0:
            st[T_HO_ELAPSED] = elapsed + dt
        else:
            st[T_HANDOVER] = 0.0
    if st[T_WINDOW] != 0.0:
        tau = _min(_max(tau, st[T_WIN_LO]), st[T_WIN_HI])
    st[T_TAU_CMD] = tau
    dp: float = tau / kc[K_KTAU]
    lim = kc[K_DP_MAX]
    dp = lim if dp > lim else -lim if dp < -lim else dp
    st[T_DP] = dp
    return dp


@inlined
def _output(kc: Any, xs: Any, master: bool, now_s: float, out: State, sample: State) -> None:
    """The tick's output row (StepOutput's fields from omega on) and the sample to send, made now."""
    st, est, cs, arm = xs[X_STATION], xs[X_EST], xs[X_COUPLING], xs[X_ARMING]
    link_ok = 1.0 if xs[X_LINK][L_STATE] == L_OK else 0.0
    armed = arm[A_STATE]
    out[0], out[1], out[2], out[3] = st[T_OMEGA], st[T_REF0], st[T_THETA_D], st[T_TAU_HAT]
    out[4], out[5], out[6], out[7] = est[0], est[1], est[2], st[T_TAU_CMD]
    out[8], out[9], out[10], out[11] = st[T_PEER_TAU], st[T_FADE], st[T_RTT], link_ok
    if master:
        out[12], out[17], out[18] = cs[M_PORT], cs[M_MODEL_K], cs[M_MODEL_TH]
    else:
        out[12], out[17], out[18] = cs[S_OMEGA_SD], cs[S_MODEL_K], cs[S_MODEL_TH]
    out[13], out[14], out[15], out[16] = cs[E_IN], cs[E_OUT], cs[E_W], cs[E_PC]
    out[19] = armed
    # the sample
    seq = st[T_SEQ]
    st[T_SEQ] = seq + 1.0
    i = int(seq) % _RING
    xs[X_SENT_SEQ][i] = seq
    xs[X_SENT_T][i] = now_s
    # (clamped: a sample released a hair after this tick's clock reading must not give < 0)
    hold = _max(0.0, now_s - st[T_PEER_RELEASED]) if st[T_PEER_SEQ] >= 0 else 0.0
    for j in range(len(sample)):
        sample[j] = 0.0
    sample[I_SEQ], sample[I_T], sample[I_THETA], sample[I_OMEGA] = seq, now_s, st[T_THETA], st[T_OMEGA]
    sample[I_TAU_HAT], sample[I_ECHO_SEQ], sample[I_ECHO_HOLD] = st[T_TAU_HAT], st[T_PEER_SEQ], hold
    sample[I_EPOCH], sample[I_RX_OK], sample[I_ARMED] = kc[K_EPOCH], link_ok, armed
    sample[I_COUPLING], sample[I_E_IN], sample[I_E_OUT], sample[I_WAVE] = kc[K_COUPLING], cs[E_IN], cs[E_OUT], cs[WAVE]
    if master:
        sample[I_TAU_R] = cs[M_TAU_R]
    else:
        sample[I_MODEL_THETA], sample[I_MODEL_K] = cs[S_MODEL_TH], cs[S_MODEL_K]
        if int(kc[K_COUPLING]) == couplings.MMT:
            sample[I_MODEL_B] = cs[S_MODEL_B]


@inlined
def _arming_tick(
    pc: Any, xs: Any, smp: Row, fresh: bool, has: bool, budget_s: float, now_s: float, master: bool
) -> None:
    """The peer's arming state, from its newest fresh sample."""
    if fresh and has:
        arming_peer(pc[P_ARMING], xs[X_ARMING], smp[I_ARMED], now_s, master, budget_s)


@inlined
def _watch(kc: Any, pc: Any, xs: Any, now_s: float, dt: float) -> None:
    """The arming watchdog's signals of this tick (after the command)."""
    st = xs[X_STATION]
    arming_watch(pc[P_ARMING], xs[X_ARMING], xs[X_WT], xs[X_WV], now_s, dt, st[T_DP], kc[K_DP_MAX], xs[X_COUPLING][E_W])


@inlined
def master_step(
    kc: Any,
    pc: Any,
    xs: Any,
    smp: Row,
    has: bool,
    arrived_s: float,
    released_s: float,
    budget_s: float,
    theta: float,
    p1: float,
    p2: float,
    now_s: float,
    dt: float,
    th: float,
    dth: float,
    ddth: float,
    out: State,
    sample: State,
) -> float:
    """One tick of the master (see :meth:`MasterStation.step`); ``th``, ``dth``, ``ddth``: the task's
    theta_d now. Returns the command [bar]; ``out`` and ``sample`` get the rest."""
    st = xs[X_STATION]
    _sense(kc, pc, xs, theta, p1, p2, dt)
    new = has and smp[I_SEQ] != st[T_PEER_SEQ]
    fresh = _link(kc, xs, smp, has, arrived_s, released_s, budget_s, now_s)
    _arming_tick(pc, xs, smp, fresh, has, budget_s, now_s, True)
    step = dt / kc[K_FADE_S]
    # the operator is shown the slave's force only while armed (it fades in and out)
    if fresh and xs[X_ARMING][A_STATE] == 2.0:
        st[T_FADE] = _min(1.0, st[T_FADE] + step)
    else:
        st[T_FADE] = _max(0.0, st[T_FADE] - step)
    # the channel's port: the impedance filter's output the arm tracks (its sensor's otherwise);
    # the reflected torque never exceeds what the slave's muscles can push, nor changes faster
    # than the watchdog's rate (every coupling bounds it: bilateral.coupling.bound)
    impedance = st[T_IMPEDANCE] != 0.0
    filtered = impedance and kc[K_FILTER_PORT] != 0.0
    fs, glide = xs[X_FILTER], xs[X_GLIDE]
    if filtered:
        port0, port1 = st[T_REF0], st[T_REF1]
    else:
        port0, port1 = st[T_THETA], st[T_OMEGA]
    pr0 = pr1 = pr2 = pr3 = 0.0
    if filtered:  # where the filter's output ends this step, and how the reflected torque moves it
        y, v, s_y, s_v = zoh_predict(fs, -st[T_TAU_HAT])
        pr0, pr1, pr2, pr3 = th + y + glide_value(glide, now_s)[0], dth + v, -s_y, -s_v
    tau_r = master_reflect(
        int(kc[K_COUPLING]),
        pc[P_COUPLING],
        xs[X_COUPLING],
        smp,
        has,
        new and fresh,
        st[T_FADE],
        port0,
        port1,
        st[T_TAU_HAT],
        dt,
        filtered,
        pr0,
        pr1,
        pr2,
        pr3,
    )
    st[T_TAU_SD] = st[T_PEER_TAU] = tau_r
    st[T_STARTED] = 1.0
    st[T_THETA_D] = th  # the task's theta_d (before any glide or impedance), for records
    if impedance:
        zoh_step(pc[P_FILTER], fs, -st[T_TAU_HAT] - tau_r)
        th, dth, ddth = th + fs[ZY], dth + fs[ZV], ddth + fs[ZACC]
    if st[T_RESUME] != 0.0:
        st[T_RESUME] = 0.0
        glide_start(glide, st[T_REF0] - th, now_s)
    g, dg = glide_value(glide, now_s)
    th, dth = _limit(kc, st, th + g, dth + dg, kc[K_MAX_RATE] * dt + kc[K_QUANTUM])
    dp = _actuate(kc, pc, xs, th, dth, ddth, dt)
    _watch(kc, pc, xs, now_s, dt)
    _output(kc, xs, True, now_s, out, sample)
    return dp


@inlined
def slave_step(
    kc: Any,
    pc: Any,
    xs: Any,
    smp: Row,
    has: bool,
    arrived_s: float,
    released_s: float,
    budget_s: float,
    theta: float,
    p1: float,
    p2: float,
    now_s: float,
    dt: float,
    out: State,
    sample: State,
) -> float:
    """One tick of the slave (see :meth:`SlaveStation.step`)."""
    st = xs[X_STATION]
    _sense(kc, pc, xs, theta, p1, p2, dt)
    fs, glide = xs[X_FILTER], xs[X_GLIDE]
    if st[T_HAS_HELD] == 0.0:  # first tick: hold where the arm is
        st[T_HELD], st[T_HAS_HELD] = theta, 1.0
        fs[ZY], fs[ZV], fs[ZACC] = theta, 0.0, 0.0
    new = has and smp[I_SEQ] != st[T_PEER_SEQ]
    fresh = _link(kc, xs, smp, has, arrived_s, released_s, budget_s, now_s)
    _arming_tick(pc, xs, smp, fresh, has, budget_s, now_s, False)
    st[T_PEER_TAU] = smp[I_TAU_HAT] if has else math.nan
    rate = 0.0
    st[T_WINDOW] = 0.0
    arm = xs[X_ARMING]
    if fresh and has and arm[A_STATE] != 0.0:  # disarmed: hold where it is
        cs, cc = xs[X_COUPLING], pc[P_COUPLING]
        omega = st[T_OMEGA]
        th_c, w_c = slave_reference(int(kc[K_COUPLING]), cc, cs, smp, new, theta, omega, st[T_TAU_HAT], dt)
        bounded, lo, hi = slave_window(cc, cs, theta)
        st[T_WINDOW], st[T_WIN_LO], st[T_WIN_HI] = 1.0 if bounded else 0.0, lo, hi
        held = st[T_HELD]
        if xs[X_LINK][L_JOINED] != 0.0:  # entering ``ok`` (or a new coupling): glide onto the master
            glide_start(glide, held - th_c, now_s)
        g, dg = glide_value(glide, now_s)
        target = th_c + g
        # Whatever arrives, the reference moves no faster than max_rate; and no faster than the
        # master itself moves (its sent speed, the coupling's and the glide's) plus the resume
        # speed and one encoder count. Samples held back for a while and then delivered together
        # (a flooded or congested receiver, a hiccup shorter than the watchdog's margin) would
        # otherwise make the reference catch up all that motion in one tick; it catches up at
        # the resume speed instead. Normal running never reaches the bound (the master's step
        # exceeds its speed x period by at most 0.05 deg, under a count).
        pace = _max(abs(smp[I_OMEGA]), abs(w_c)) + abs(dg)
        step = _min(kc[K_MAX_RATE] * dt, (pace + kc[K_CATCH_UP]) * dt + kc[K_QUANTUM])
        if abs(target - held) > step:
            target = held + math.copysign(step, target - held)
            st[T_CATCH_UPS] += 1.0
        lim = kc[K_THETA_MAX]
        if abs(target) > lim:  # and it stays inside the workspace
            target = math.copysign(lim, target)
            st[T_REF_LIMITED] += 1.0
        st[T_HELD] = target
        rate = w_c + dg
        if arm[A_STATE] == 1.0 and g == 0.0 and smp[I_ARMED] != 0.0:
            arming_aligned(pc[P_ARMING], arm, now_s, math.degrees(theta - th_c))
    ref, ref_rate, ref_acc = svf_step(pc[P_FILTER], fs, kc[K_RECEIVED] != 0.0, st[T_HELD], rate)
    dp = _actuate(kc, pc, xs, ref, ref_rate, ref_acc, dt)
    _watch(kc, pc, xs, now_s, dt)
    _output(kc, xs, False, now_s, out, sample)
    return dp


_SAMPLE_INTS = tuple(i for i, name in enumerate(SAMPLE_FIELDS) if name in SAMPLE_INT_FIELDS)
_NO_SAMPLE = np.zeros(len(SAMPLE_FIELDS))


class Station:
    """What master and slave share: sensing, observers, controller, coupling, link bookkeeping.

    The tick is :func:`master_step` or :func:`slave_step` on the station's state ``s`` (``T_*``)
    and its parts'; the attributes below are views of ``s``."""

    coupling: couplings.MasterCoupling | couplings.SlaveCoupling
    PEER = ""  # the other side's name (each side's class says)

    def __init__(
        self,
        side: SideParams,
        nominal: NominalParams,
        watchdog: WatchdogParams,
        encoder_quantum_rad: float,
        coupling: couplings.CouplingParams,
        epoch: int = 0,
        arming: ArmingParams = ArmingParams(),
    ) -> None:
        self.s = [0.0] * N_STATION
        self.epoch = epoch  # this run's number in every sample (a restart draws another)
        self.nominal = nominal
        self.coupling_params = coupling
        self.peer_coupling = -1  # the coupling code of the peer's newest sample (-1: none yet)
        self.watchdog = watchdog
        self._quantum = encoder_quantum_rad
        self.side = side
        self.vel = VelocityEstimator(side.velocity_cutoff_rad_s)
        self.bank = ObserverBank(side.observers, nominal, encoder_quantum_rad)
        self.controller = make_controller(side.controller, side.gains, nominal)
        self._sent_seq = [-1.0] * _RING
        self._sent_t = [0.0] * _RING
        self.machine = LinkMachine()  # the link's state: the one owner
        self.arming = ArmingMachine(arming)  # whether the arms are coupled: the one owner
        self.reset_link()
        # for records; each side fills what applies to it (NaN: not applicable)
        self.theta_d = math.nan  # the master's task reference
        self.fade = math.nan  # the master's reflected-force fade
        self.peer_tau_nm = math.nan  # master: reflected tau_hat_sd; slave: received tau_hat_md
        self.impedance_params: ImpedanceParams | None = None  # the master's impedance filter
        self._theta_max = math.radians(watchdog.workspace_deg)
        self._max_rate = math.radians(watchdog.max_ref_rate_deg_s)
        self._catch_up_rate = math.radians(watchdog.resume_rate_deg_s)
        self._out = [0.0] * N_OUT
        self._sample_out = [0.0] * len(SAMPLE_FIELDS)
        self._received = False  # (the slave's reference filter says)
        self._args: tuple[tuple[Any, ...], tuple[Any, ...], tuple[Any, ...]] | None = None
        self._tick: Any = None  # the compiled tick (:meth:`compile`), or None: the kernels as Python

    theta_rad = state_field(T_THETA)
    omega_rad_s = state_field(T_OMEGA)
    tau_meas_nm = state_field(T_TAU_MEAS)
    tau_hat_nm = state_field(T_TAU_HAT)
    tau_cmd_nm = state_field(T_TAU_CMD)
    delta_p_bar = state_field(T_DP)
    theta_d = state_field(T_THETA_D)
    fade = state_field(T_FADE)
    peer_tau_nm = state_field(T_PEER_TAU)
    observer_resets = int_field(T_RESETS, "observers restarted after a non-finite estimate")
    catch_ups = int_field(T_CATCH_UPS, "slave: ticks its reference was held to the master's pace (a burst caught up)")
    ref_limited = int_field(T_REF_LIMITED, "ticks the position reference was held to the rate cap or the workspace")
    seq = int_field(T_SEQ)
    rtt_s = state_field(T_RTT)
    clock_offset_s = state_field(T_CLOCK_OFFSET)
    peer_seq = int_field(T_PEER_SEQ)
    peer_coupling = int_field(T_PEER_COUPLING)

    @property
    def peer_rx_ok(self) -> bool:
        """The peer says it receives this station's samples fresh."""
        return self.s[T_PEER_RX_OK] != 0.0

    @peer_rx_ok.setter
    def peer_rx_ok(self, x: bool) -> None:
        self.s[T_PEER_RX_OK] = 1.0 if x else 0.0

    @property
    def ref(self) -> tuple[float, float, float]:
        """The position reference commanded last, with its rate and acceleration."""
        s = self.s
        return float(s[T_REF0]), float(s[T_REF1]), float(s[T_REF2])

    @property
    def _handover(self) -> tuple[float | None, float] | None:
        s = self.s
        if s[T_HANDOVER] == 0.0:
            return None
        return (float(s[T_HO_OFFSET]) if s[T_HO_KNOWN] != 0.0 else None), float(s[T_HO_ELAPSED])

    def _hand_over(self) -> None:
        """The next tick hands the command over bumplessly (its offset taken then)."""
        s = self.s
        s[T_HANDOVER], s[T_HO_KNOWN], s[T_HO_OFFSET], s[T_HO_ELAPSED] = 1.0, 0.0, 0.0, 0.0

    @property
    def _window(self) -> tuple[float, float] | None:
        s = self.s
        return (float(s[T_WIN_LO]), float(s[T_WIN_HI])) if s[T_WINDOW] != 0.0 else None

    def reset_link(self) -> None:
        """Forget the peer (sequence numbers, RTT, link state)."""
        s = self.s
        s[T_SEQ] = 0.0
        self.machine.reset()
        s[T_RTT] = math.nan
        # the peer's clock minus this one (NTP's estimate from the echo with the shortest round trip
        # in the last 2 s: the path taken as symmetric), and that round trip
        s[T_CLOCK_OFFSET] = math.nan
        s[T_OFFSET_RTT], s[T_OFFSET_AT] = math.inf, -math.inf
        s[T_PEER_SEQ] = -1.0
        s[T_PEER_RX_OK] = 0.0  # the peer says it receives this station's samples fresh
        s[T_PEER_RELEASED] = 0.0

    @property
    def link(self) -> str:
        """The link's state (:mod:`bilateral.linkstate`): ``waiting``, ``ok`` or ``lost``."""
        return self.machine.state

    @property
    def link_trips(self) -> int:
        """How often the link went from ``ok`` to ``lost``."""
        return self.machine.trips

    def prepare(self, dt: float) -> None:
        """Do the one-off work (filter discretisation) before the first real-time tick."""

    def on_stall(self, now_s: float) -> None:
        """The station's own loop did not run for longer than the link timeout (its process was
        stopped or starved): whatever the peer sent meanwhile is not fresh, so it is a link loss,
        and the station resumes as after any loss (gliding, never jumping)."""
        self.machine.stall(now_s)

    def start_task(self, scenario: Scenario, now_s: float) -> None:
        """A scenario starts (the master follows its theta_d; the slave has no task of its own)."""

    def arm(self, now_s: float) -> None:
        """An arm request (:mod:`bilateral.arming`): ``disarmed`` -> ``aligning``."""
        self.arming.arm(now_s)

    def disarm(self, why: str, now_s: float) -> None:
        """Uncouple the arms now, for ``why``."""
        self.arming.disarm(why, now_s)

    def set_impedance(self, params: ImpedanceParams, dt: float | None = None) -> None:
        """New impedance-filter parameters (the master's; the slave has none)."""
        raise ValueError("only the master has an impedance filter")

    def apply_side(self, side: SideParams) -> None:
        """Swap controller/observer choice and gains at a tick boundary, without a bump.

        Changed observer gains rebuild the observers with each estimate starting where it was; a
        changed law, gains or selected observer hand over bumplessly: the difference between the
        last torque and the new law's first output fades out over ``HANDOVER_S`` (minimum jerk).
        """
        bank, controller = self.bank, self.controller
        if side.observers != self.side.observers:
            # the new observers start where the old ones were, but never from a non-finite estimate
            start = {n: v if math.isfinite(v) else 0.0 for n, v in self.bank.estimates.items()}
            bank = ObserverBank(side.observers, self.nominal, self._quantum)
            bank.reset(start)
        if side.controller != self.side.controller or side.gains != self.side.gains:
            controller = make_controller(side.controller, side.gains, self.nominal)
        # everything built: only now does the station change (a failure above changed nothing)
        self.bank, self.controller = bank, controller
        if side != self.side:
            self._hand_over()  # offset taken at the next tick
        self.side = side
        self._rebuild()

    def set_coupling(self, params: couplings.CouplingParams, now_s: float) -> None:
        """Switch the coupling (or its parameters) at a tick boundary, without a bump: the
        energy accounts carry over, the valve command hands over as for a new law."""
        half = self._make_coupling(params)
        half.carry(self.coupling)  # type: ignore[arg-type]  # (each side's half takes over its own kind)
        self.coupling, self.coupling_params = half, params
        self._hand_over()
        self._rebuild()

    def _make_coupling(self, params: couplings.CouplingParams) -> couplings.MasterCoupling | couplings.SlaveCoupling:
        raise NotImplementedError

    def step(
        self, theta_rad: float, p1_bar: float, p2_bar: float, rx: Received[Sample] | None, now_s: float, dt: float
    ) -> StepOutput:
        """One tick: the measurement, the newest peer sample (None before the first), the time."""
        raise NotImplementedError

    @property
    def link_out(self) -> str:
        """The other direction, as the peer's receiver reports it: ``ok``, ``lost``, or ``unknown``
        while this station hears nothing fresh from the peer."""
        if self.link != LINK_OK:
            return "unknown"
        return LINK_OK if self.peer_rx_ok else LINK_LOST

    @property
    def coupling_mismatch(self) -> bool:
        """The peer's samples say it runs another coupling."""
        code: int = self.peer_coupling
        return code >= 0 and code != couplings.CODE[self.coupling_params.kind]

    def kernel_args(self, dt: float) -> tuple[tuple[Any, ...], tuple[Any, ...], tuple[Any, ...]]:
        """What a tick kernel takes first: the station's constants, its parts' constants, and every
        state (the filter discretised for ``dt``, the arming window's ring with room). Built once,
        and again after an operation replaced a part (:meth:`_rebuild`)."""
        zoh = self.filter_zoh()
        zoh.prepare(dt)
        arming = self.arming
        arming.room()
        args = self._args
        if args is None or args[2][X_WT] is not arming.wt:
            args = self._args = self._build_args()
        return args

    def _rebuild(self) -> None:
        """A part was replaced: the next tick builds the kernel's arguments again."""
        self._args = None

    @property
    def compiled(self) -> bool:
        """Whether each tick runs as one compiled call (:meth:`compile`)."""
        return self._tick is not None

    def compile(self, dt: float) -> None:
        """From the next tick on (of period ``dt``), run each tick as one compiled call of the same
        kernels: :func:`master_step` or :func:`slave_step` with everything it calls inlined (the
        records stay the same to the bit: tests/test_kernels.py). The states become float64 arrays,
        held by the same objects, so every view and operation reads and writes them as before.
        The first compile of a version of the package takes tens of seconds; afterwards the
        kernels' cache loads it in about a second.

        Raises:
            RuntimeError: numba is not installed (or ``TELEOP_KERNELS=python``).
        """
        master = isinstance(self, MasterStation)
        tick: Any = kernels.compiled_once(master_step if master else slave_step)
        self._tick = tick
        self._rebuild()
        # numba compiles at the first call: make it on copies now, not in a tick
        kc, pc, xs = self.kernel_args(dt)
        copies = tuple(x.copy() for x in xs)
        head = (kc, pc, copies, _NO_SAMPLE.copy(), False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, dt)
        task = (0.0, 0.0, 0.0) if master else ()  # (the master's theta_d and its rates)
        tick(*head, *task, self._out.copy(), self._sample_out.copy())

    def _as_arrays(self) -> None:
        """Every state a compiled tick takes as a float64 array, in the object that holds it (and in
        the views that share it: the coupling's energy books, the bank's estimates)."""
        bank, law = self.bank, self.controller
        owners = (
            (self, "s"),
            (self.vel, "s"),
            (bank.afob, "s"),
            (bank.ndo.core, "s"),
            (bank.rtob.kf, "s"),
            (bank.rtob.core, "s"),
            (bank, "est"),
            (law, "st"),
            (self.coupling, "s"),
            (self.machine, "s"),
            (self.arming, "s"),
            (self.arming, "wt"),
            (self.arming, "wv"),
            (self, "_sent_seq"),
            (self, "_sent_t"),
            (self.filter_zoh(), "s"),
            (self.glide, "s"),  # type: ignore[attr-defined]  # (each side has its glide)
            (self, "_out"),
            (self, "_sample_out"),
        )
        for owner, name in owners:
            x = getattr(owner, name)
            if not isinstance(x, np.ndarray):
                setattr(owner, name, np.array(x, dtype=np.float64))
        self.coupling.energy.s = self.coupling.s
        bank.estimates.est = bank.est

    def _build_args(self) -> tuple[tuple[Any, ...], tuple[Any, ...], tuple[Any, ...]]:
        if self._tick is not None:
            self._as_arrays()
        law: Any = self.controller
        kind = LAW_PID if isinstance(law, Pid) else LAW_SMC
        consts = (
            float(self.side.velocity_cutoff_rad_s),
            float(self.nominal.k_tau),
            float(OBSERVERS.index(self.side.observer)),
            float(kind),
            float(couplings.CODE[self.coupling.name]),
            self._theta_max,
            self._max_rate,
            float(self._quantum),
            float(self.watchdog.timeout_margin_s),
            float(self.watchdog.resume_margin_s),
            float(self.watchdog.fade_s),
            float(self.nominal.tau_max_nm),
            float(self.nominal.dp_max_bar),
            float(self.epoch),
            1.0 if getattr(self.coupling, "filter_port", False) else 0.0,
            self._catch_up_rate,
            1.0 if self._received else 0.0,
        )
        bank = self.bank
        a, as_, n, ns, kc, ks, r, rs, est = bank.kernel_args()
        zoh = self.filter_zoh()
        # (every law's constants as long as the longest law's: a compiled tick types both laws' calls)
        law_c = law.c + (0.0,) * (N_LAW_CONSTS - len(law.c))
        parts = (a, n, kc, r, law_c, self.coupling.c, self.arming.c, zoh.c)
        states = (
            self.s,
            self.vel.s,
            as_,
            ns,
            ks,
            rs,
            est,
            law.st,
            self.coupling.s,
            self.machine.s,
            self.arming.s,
            self.arming.wt,
            self.arming.wv,
            self._sent_seq,
            self._sent_t,
            zoh.s,
            self.glide.s,  # type: ignore[attr-defined]  # (each side has its glide)
        )
        return consts, parts, states

    def filter_zoh(self) -> SecondOrderZOH:
        """The filter the tick runs: the master's impedance filter, the slave's reference filter."""
        raise NotImplementedError

    def _finish(self, dp: float, link_was: float, now_s: float) -> StepOutput:
        """After the kernel: the transitions it took kept, its numbers as a StepOutput and Sample."""
        self.machine.keep(link_was, now_s)
        self.arming.keep(now_s, self.PEER, self.nominal.dp_max_bar)
        so, o = self._sample_out, self._out
        vals: list[Any] = so.tolist() if isinstance(so, np.ndarray) else list(so)
        for i in _SAMPLE_INTS:
            vals[i] = int(vals[i])
        if isinstance(o, np.ndarray):
            o = o.tolist()
        return StepOutput(dp, Sample(*vals), *o[:19], int(o[19]))  # type: ignore[arg-type, call-arg]


def _received(rx: Received[Sample] | None) -> tuple[Any, bool, float, float, float]:
    """A received sample as a tick kernel takes it: its wire values, whether there is one, its times."""
    if rx is None:
        return couplings.NO_SAMPLE, False, 0.0, 0.0, 0.0
    return sample_values(rx.sample), True, rx.arrived_s, rx.released_s, rx.budget_s


class MasterStation(Station):
    """The operator's side: tracks theta_d, or the impedance filter's theta_mf in contact work."""

    PEER = "slave"

    def __init__(
        self,
        side: SideParams = SideParams(),
        nominal: NominalParams = NominalParams(),
        impedance: ImpedanceParams = ImpedanceParams(),
        watchdog: WatchdogParams = WatchdogParams(),
        encoder_quantum_rad: float = 2 * math.pi / 4096,
        coupling: couplings.CouplingParams = couplings.CouplingParams(),
        epoch: int = 0,
        arming: ArmingParams = ArmingParams(),
    ) -> None:
        super().__init__(side, nominal, watchdog, encoder_quantum_rad, coupling, epoch, arming)
        self.impedance_params = impedance
        self.coupling: couplings.MasterCoupling = self._make_coupling(coupling)
        self.filter = ImpedanceFilter(impedance.j_d, impedance.b_d, impedance.k_d)
        self.glide = Glide(watchdog.resume_rate_deg_s * math.pi / 180.0)
        self.reference: Reference = zero_reference
        self.fade = 0.0
        self.theta_d = 0.0

    t0_s = state_field(T_T0)
    tau_sd_hat_nm = state_field(T_TAU_SD)

    @property
    def impedance(self) -> bool:
        return self.s[T_IMPEDANCE] != 0.0

    @impedance.setter
    def impedance(self, on: bool) -> None:
        self.s[T_IMPEDANCE] = 1.0 if on else 0.0

    def filter_zoh(self) -> SecondOrderZOH:
        return self.filter._f

    def _make_coupling(self, params: couplings.CouplingParams) -> couplings.MasterCoupling:
        half = couplings.make(
            params,
            "master",
            tau_max_nm=self.nominal.tau_max_nm,
            rate_nm_s=self.watchdog.reflect_rate_nm_s,
            damping_nms_rad=self.impedance_params.b_d if self.impedance_params else 0.0,
        )
        assert isinstance(half, couplings.MasterCoupling)
        return half

    def set_task(self, reference: Reference, impedance: bool, now_s: float) -> None:
        """Start following a new theta_d; scenario time restarts at ``now_s``.

        Once running, the reference glides from where it was onto the new one (at the
        watchdog's resume speed) instead of jumping; the impedance filter keeps its state.
        """
        if self.s[T_STARTED] != 0.0:
            old = self.ref[0]
            self.glide.start(old - reference(0.0)[0] - (self.filter.y if impedance else 0.0), now_s)
        if not impedance:
            self.filter.reset()
        self.reference = reference
        self.impedance = impedance
        self.t0_s = now_s

    def prepare(self, dt: float) -> None:
        self.filter.prepare(dt)

    def on_stall(self, now_s: float) -> None:
        super().on_stall(now_s)
        self.fade = 0.0  # the reflected force fades back in
        self.s[T_RESUME] = 1.0  # theta_d moved on during the stall: glide onto it

    def start_task(self, scenario: Scenario, now_s: float) -> None:
        self.set_task(scenario.reference, scenario.impedance, now_s)

    def set_impedance(self, params: ImpedanceParams, dt: float | None = None) -> None:
        """New impedance parameters; the filter state carries over (discretised for ``dt``)."""
        y, v = self.filter.y, self.filter.v
        self.impedance_params = params
        self.filter = ImpedanceFilter(params.j_d, params.b_d, params.k_d)
        self.filter.reset(y, v)
        self._rebuild()
        if isinstance(self.coupling, couplings.MmtMaster):
            self.coupling.damping = params.b_d  # the tank's income
        if dt is not None:
            self.filter.prepare(dt)

    def step(
        self, theta_rad: float, p1_bar: float, p2_bar: float, rx: Received[Sample] | None, now_s: float, dt: float
    ) -> StepOutput:
        """One tick (:func:`master_step`).

        Args:
            theta_rad: Encoder angle.
            p1_bar: Measured pressure, muscle 1.
            p2_bar: Measured pressure, muscle 2.
            rx: Newest sample from the slave, or None.
            now_s: Station time.
            dt: Control period.

        Returns:
            (delta P command [bar], sample to send).
        """
        kc, pc, xs = self.kernel_args(dt)
        smp, has, arrived, released, budget = _received(rx)
        th, dth, ddth = self.reference(now_s - self.s[T_T0])
        link_was = self.machine.s[L_STATE]
        tick = self._tick
        if tick is None:
            step: Any = master_step
        else:  # (floats only: another type would compile another version, mid-run)
            step, smp = tick, np.array(smp, dtype=np.float64) if has else _NO_SAMPLE
            theta_rad, p1_bar, p2_bar = float(theta_rad), float(p1_bar), float(p2_bar)
            now_s, dt = float(now_s), float(dt)
            arrived, released, budget = float(arrived), float(released), float(budget)
            th, dth, ddth = float(th), float(dth), float(ddth)
        dp = step(
            kc,
            pc,
            xs,
            smp,
            has,
            arrived,
            released,
            budget,
            theta_rad,
            p1_bar,
            p2_bar,
            now_s,
            dt,
            th,
            dth,
            ddth,
            self._out,
            self._sample_out,
        )
        return self._finish(float(dp), link_was, now_s)


class SlaveStation(Station):
    """The remote side: tracks the received theta_m; rate and acceleration from a filter on it."""

    PEER = "master"

    def __init__(
        self,
        side: SideParams = SideParams(),
        nominal: NominalParams = NominalParams(),
        reference_filter: ReferenceFilterParams = ReferenceFilterParams(),
        watchdog: WatchdogParams = WatchdogParams(),
        encoder_quantum_rad: float = 2 * math.pi / 4096,
        coupling: couplings.CouplingParams = couplings.CouplingParams(),
        epoch: int = 0,
        arming: ArmingParams = ArmingParams(),
    ) -> None:
        super().__init__(side, nominal, watchdog, encoder_quantum_rad, coupling, epoch, arming)
        self.coupling: couplings.SlaveCoupling = self._make_coupling(coupling)
        self.svf = ReferenceFilter(reference_filter.omega_rad_s, reference_filter.velocity)
        self._received = reference_filter.velocity == "received"
        self.glide = Glide(watchdog.resume_rate_deg_s * math.pi / 180.0)

    @property
    def held_rad(self) -> float | None:
        """The reference the slave holds (None before its first tick)."""
        return float(self.s[T_HELD]) if self.s[T_HAS_HELD] != 0.0 else None

    def filter_zoh(self) -> SecondOrderZOH:
        return self.svf._svf

    def _make_coupling(self, params: couplings.CouplingParams) -> couplings.SlaveCoupling:
        half = couplings.make(params, "slave", quantum_rad=self._quantum, joint_k_nm_rad=self.nominal.k_nm)
        assert isinstance(half, couplings.SlaveCoupling)
        return half

    def set_coupling(self, params: couplings.CouplingParams, now_s: float) -> None:
        super().set_coupling(params, now_s)
        self.machine.rejoin()  # the new coupling's reference is glided onto, never jumped to

    def arm(self, now_s: float) -> None:
        was = self.arming.state
        super().arm(now_s)
        if was == DISARMED and self.arming.state == ALIGNING:
            self.machine.rejoin()  # glide from where the arm holds onto the master

    def prepare(self, dt: float) -> None:
        self.svf.prepare(dt)

    def step(
        self, theta_rad: float, p1_bar: float, p2_bar: float, rx: Received[Sample] | None, now_s: float, dt: float
    ) -> StepOutput:
        """One tick (:func:`slave_step`; arguments as :meth:`MasterStation.step`; ``rx`` comes from
        the master)."""
        kc, pc, xs = self.kernel_args(dt)
        smp, has, arrived, released, budget = _received(rx)
        link_was = self.machine.s[L_STATE]
        tick = self._tick
        if tick is None:
            step: Any = slave_step
        else:
            step, smp = tick, np.array(smp, dtype=np.float64) if has else _NO_SAMPLE
            theta_rad, p1_bar, p2_bar = float(theta_rad), float(p1_bar), float(p2_bar)
            now_s, dt = float(now_s), float(dt)
            arrived, released, budget = float(arrived), float(released), float(budget)
        dp = step(
            kc,
            pc,
            xs,
            smp,
            has,
            arrived,
            released,
            budget,
            theta_rad,
            p1_bar,
            p2_bar,
            now_s,
            dt,
            self._out,
            self._sample_out,
        )
        return self._finish(float(dp), link_was, now_s)
