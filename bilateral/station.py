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
from typing import NamedTuple

from . import coupling as couplings
from .arming import ALIGNING, DISARMED, ArmingMachine, ArmingParams
from .arming import CODE as ARMING_CODE
from .controllers import CONTROLLERS, ControlInput, ControllerParams, make_controller
from .filters import ImpedanceFilter, ReferenceFilter, VelocityEstimator
from .link import Received
from .linkstate import LOST as LINK_LOST
from .linkstate import OK as LINK_OK
from .linkstate import LinkMachine
from .model import NominalParams
from .observers import OBSERVERS, JointSample, ObserverBank, ObserverParams, afob_stability
from .params import Params, choice, param
from .sample import Sample
from .scenarios import Reference, Scenario, zero_reference
from .trajectories import Glide, min_jerk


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


class Station:
    """What master and slave share: sensing, observers, controller, coupling, link bookkeeping."""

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
        self._js = JointSample(0.0, 0.0, 0.0)
        self._ci = ControlInput(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._sent_seq = [-1] * _RING
        self._sent_t = [0.0] * _RING
        self.machine = LinkMachine()  # the link's state: the one owner
        self.arming = ArmingMachine(arming)  # whether the arms are coupled: the one owner
        self.reset_link()
        self.theta_rad = self.omega_rad_s = self.tau_meas_nm = self.tau_hat_nm = 0.0
        self.tau_cmd_nm = self.delta_p_bar = 0.0
        self.ref = (0.0, 0.0, 0.0)
        self._started_ref = False  # a reference was commanded (the first one is not a step)
        self._handover: tuple[float | None, float] | None = None
        # for records; each side fills what applies to it (NaN: not applicable)
        self.theta_d = math.nan  # the master's task reference
        self.fade = math.nan  # the master's reflected-force fade
        self.peer_tau_nm = math.nan  # master: reflected tau_hat_sd; slave: received tau_hat_md
        self.impedance_params: ImpedanceParams | None = None  # the master's impedance filter
        self.observer_resets = 0  # observers restarted after a non-finite estimate
        self.catch_ups = 0  # slave: ticks its reference was held to the master's pace (a burst caught up)
        self._theta_max = math.radians(watchdog.workspace_deg)
        self._max_rate = math.radians(watchdog.max_ref_rate_deg_s)
        self.ref_limited = 0  # ticks the position reference was held to the rate cap or the workspace
        self._window: tuple[float, float] | None = None  # bounds on the command (a coupling's)

    def reset_link(self) -> None:
        """Forget the peer (sequence numbers, RTT, link state)."""
        self.seq = 0
        self.machine.reset()
        self.rtt_s = math.nan
        # the peer's clock minus this one (NTP's estimate from the echo with the shortest round trip
        # in the last 2 s: the path taken as symmetric), and that round trip
        self.clock_offset_s = math.nan
        self._offset_rtt_s, self._offset_at_s = math.inf, -math.inf
        self.peer_seq = -1
        self.peer_rx_ok = False  # the peer says it receives this station's samples fresh
        self._peer_released_s = 0.0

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

    def _arming_tick(self, rx: Received[Sample] | None, fresh: bool, now_s: float) -> None:
        """The peer's arming state, from its newest fresh sample."""
        if fresh and rx is not None:
            self.arming.peer(rx.sample.armed, now_s, self.PEER, rx.budget_s)

    def _watch(self, now_s: float, dt: float) -> None:
        """The arming watchdog's signals of this tick (after the command)."""
        self.arming.watch(now_s, dt, self.delta_p_bar, self.nominal.dp_max_bar, self.coupling.energy.w_j)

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
            self._handover = (None, 0.0)  # offset taken at the next tick
        self.side = side

    def set_coupling(self, params: couplings.CouplingParams, now_s: float) -> None:
        """Switch the coupling (or its parameters) at a tick boundary, without a bump: the
        energy accounts carry over, the valve command hands over as for a new law."""
        half = self._make_coupling(params)
        half.carry(self.coupling)  # type: ignore[arg-type]  # (each side's half takes over its own kind)
        self.coupling, self.coupling_params = half, params
        self._handover = (None, 0.0)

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
        return self.peer_coupling >= 0 and self.peer_coupling != couplings.CODE[self.coupling_params.kind]

    def _sense(self, theta_rad: float, p1_bar: float, p2_bar: float, dt: float) -> None:
        js = self._js
        js.theta_rad = self.theta_rad = theta_rad
        js.omega_rad_s = self.omega_rad_s = self.vel.step(theta_rad, dt)
        js.tau_nm = self.tau_meas_nm = self.nominal.tau_from_pressures(p1_bar, p2_bar)
        est = self.bank.step(js, dt)
        if not math.isfinite(est["afob"] + est["ndo"] + est["rtob"]):  # NaN and inf propagate
            self.observer_resets += self.bank.recover()
        self.tau_hat_nm = est[self.side.observer]

    def _link(self, rx: Received[Sample] | None, now_s: float) -> bool:
        """Update link state and RTT from the newest peer sample; True while the link is fresh."""
        if rx is None:
            self.machine.idle()
            return False
        s = rx.sample
        if s.seq != self.peer_seq:
            self.peer_seq = s.seq
            self.peer_coupling = s.coupling
            self._peer_released_s = rx.released_s
            self.peer_rx_ok = s.rx_ok == 1
            e = s.echo_seq
            if e >= 0 and self._sent_seq[e % _RING] == e:
                sent = self._sent_t[e % _RING]
                rtt = now_s - sent - s.echo_hold_s
                if rtt >= 0.0:  # (a clock that stepped back gives none)
                    self.rtt_s = rtt
                    if rtt <= self._offset_rtt_s or now_s - self._offset_at_s > 2.0:
                        # the peer took this station's sample in at s.t_s - hold on its clock, and
                        # this station's clock read sent + rtt/2 then (a symmetric path)
                        self.clock_offset_s = (s.t_s - s.echo_hold_s) - (sent + 0.5 * rtt)
                        self._offset_rtt_s, self._offset_at_s = rtt, now_s
        # resuming after a loss takes a live sample (not the tail of a backlog): a tighter margin
        margin = self.watchdog.timeout_margin_s if self.link == LINK_OK else self.watchdog.resume_margin_s
        fresh = -margin <= now_s - rx.arrived_s <= rx.budget_s + margin  # (arrived "later": a clock stepped)
        return self.machine.sample(fresh, now_s)

    def _limit(self, target: float, rate: float, step: float) -> tuple[float, float]:
        """The position reference moves at most ``step`` from where it was and stays inside the
        workspace, whatever was asked (its rate is held to the cap too); counts the ticks it had to."""
        last = self.ref[0]
        lim = self._theta_max
        lo, hi = (max(last - step, -lim), min(last + step, lim)) if self._started_ref else (-lim, lim)
        out = min(max(target, lo), hi)
        if out != target:
            self.ref_limited += 1
            rate = min(max(rate, -self._max_rate), self._max_rate)
        return out, rate

    def _actuate(self, ref: tuple[float, float, float], dt: float) -> float:
        ci = self._ci
        ci.theta_rad, ci.omega_rad_s = self.theta_rad, self.omega_rad_s
        ci.ref_rad, ci.ref_rate, ci.ref_acc = ref
        ci.tau_hat_nm = self.tau_hat_nm
        self.ref = ref
        self._started_ref = True
        tau = self.controller.step(ci, dt)
        if tau != tau:  # a law must never hand NaN to the valves
            tau = 0.0
            self.controller.reset()
        if self._handover is not None:
            offset, elapsed = self._handover
            if offset is None:  # from the torque the valves applied, not an unclamped command
                lim = self.nominal.tau_max_nm
                offset = min(max(self.tau_cmd_nm, -lim), lim) - tau
            w = 1.0 - min_jerk(elapsed / HANDOVER_S)[0]
            tau += offset * w
            self._handover = (offset, elapsed + dt) if w > 0.0 else None
        if self._window is not None:
            tau = min(max(tau, self._window[0]), self._window[1])
        self.tau_cmd_nm = tau
        self.delta_p_bar = self.nominal.delta_p_for(tau)
        return self.delta_p_bar

    def _output(self, delta_p_bar: float, now_s: float) -> StepOutput:
        """The tick's output, the sample to send made now."""
        est, c = self.bank.estimates, self.coupling
        e = c.energy
        return StepOutput(
            delta_p_bar,
            self._sample(now_s),
            self.omega_rad_s,
            self.ref[0],
            self.theta_d,
            self.tau_hat_nm,
            est["afob"],
            est["ndo"],
            est["rtob"],
            self.tau_cmd_nm,
            self.peer_tau_nm,
            self.fade,
            self.rtt_s,
            1.0 if self.link == LINK_OK else 0.0,
            c.port_omega,
            e.e_in_j,
            e.e_out_j,
            e.w_j,
            e.pc_j,
            c.model_k,
            c.model_theta,
            self.arming.code,
        )

    def _sample(self, now_s: float) -> Sample:
        seq = self.seq
        self.seq = seq + 1
        self._sent_seq[seq % _RING] = seq
        self._sent_t[seq % _RING] = now_s
        # (clamped: a sample released a hair after this tick's clock reading must not give < 0)
        hold = max(0.0, now_s - self._peer_released_s) if self.peer_seq >= 0 else 0.0
        s = Sample(
            seq,
            now_s,
            self.theta_rad,
            self.omega_rad_s,
            self.tau_hat_nm,
            self.peer_seq,
            hold,
            epoch=self.epoch,
            rx_ok=1 if self.link == LINK_OK else 0,
            armed=self.arming.code,
        )
        self.coupling.fill(s)
        return s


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
        self.impedance = False
        self.t0_s = 0.0
        self.fade = 0.0
        self.tau_sd_hat_nm = 0.0
        self.theta_d = 0.0
        self._started = False
        self._resume = False  # after a stall of this station: glide from the last reference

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
        if self._started:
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
        self._resume = True  # theta_d moved on during the stall: glide onto it

    def start_task(self, scenario: Scenario, now_s: float) -> None:
        self.set_task(scenario.reference, scenario.impedance, now_s)

    def set_impedance(self, params: ImpedanceParams, dt: float | None = None) -> None:
        """New impedance parameters; the filter state carries over (discretised for ``dt``)."""
        y, v = self.filter.y, self.filter.v
        self.impedance_params = params
        self.filter = ImpedanceFilter(params.j_d, params.b_d, params.k_d)
        self.filter.reset(y, v)
        if isinstance(self.coupling, couplings.MmtMaster):
            self.coupling.damping = params.b_d  # the tank's income
        if dt is not None:
            self.filter.prepare(dt)

    def step(
        self, theta_rad: float, p1_bar: float, p2_bar: float, rx: Received[Sample] | None, now_s: float, dt: float
    ) -> StepOutput:
        """One tick.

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
        self._sense(theta_rad, p1_bar, p2_bar, dt)
        new = rx is not None and rx.sample.seq != self.peer_seq
        fresh = self._link(rx, now_s)
        self._arming_tick(rx, fresh, now_s)
        step = dt / self.watchdog.fade_s
        # the operator is shown the slave's force only while armed (it fades in and out)
        self.fade = min(1.0, self.fade + step) if fresh and self.arming.armed else max(0.0, self.fade - step)
        # the channel's port: the impedance filter's output the arm tracks (its sensor's otherwise);
        # the reflected torque never exceeds what the slave's muscles can push, nor changes faster
        # than the watchdog's rate (every coupling bounds it: MasterCoupling.bound)
        filtered = self.impedance and self.coupling.filter_port
        th, dth, ddth = self.reference(now_s - self.t0_s)
        port = (self.ref[0], self.ref[1]) if filtered else (self.theta_rad, self.omega_rad_s)
        pred = None
        if filtered:  # where the filter's output ends this step, and how the reflected torque moves it
            y, v, s_y, s_v = self.filter.predict(self.tau_hat_nm, dt)
            pred = (th + y + self.glide.value(now_s)[0], dth + v, s_y, s_v)
        tau_r = self.coupling.reflect(
            rx.sample if rx is not None else None, new and fresh, self.fade, port[0], port[1], self.tau_hat_nm, dt, pred
        )
        self.tau_sd_hat_nm = self.peer_tau_nm = tau_r
        self._started = True
        self.theta_d = th  # the task's theta_d (before any glide or impedance), for records
        if self.impedance:
            f = self.filter
            f.step(self.tau_hat_nm, self.tau_sd_hat_nm, dt)
            th, dth, ddth = th + f.y, dth + f.v, ddth + f.acc
        if self._resume:
            self._resume = False
            self.glide.start(self.ref[0] - th, now_s)
        g, dg = self.glide.value(now_s)
        th, dth = self._limit(th + g, dth + dg, self._max_rate * dt + self._quantum)
        dp = self._actuate((th, dth, ddth), dt)
        self._watch(now_s, dt)
        return self._output(dp, now_s)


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
        self.held_rad: float | None = None
        self.glide = Glide(watchdog.resume_rate_deg_s * math.pi / 180.0)
        self._catch_up_rate = math.radians(watchdog.resume_rate_deg_s)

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
        """One tick (arguments as :meth:`MasterStation.step`; ``rx`` comes from the master)."""
        self._sense(theta_rad, p1_bar, p2_bar, dt)
        if self.held_rad is None:  # first tick: hold where the arm is
            self.held_rad = theta_rad
            self.svf.reset(theta_rad)
        new = rx is not None and rx.sample.seq != self.peer_seq
        fresh = self._link(rx, now_s)
        self._arming_tick(rx, fresh, now_s)
        self.peer_tau_nm = rx.sample.tau_hat_nm if rx is not None else math.nan
        rate = 0.0
        self._window = None
        if fresh and rx is not None and self.arming.state != DISARMED:  # disarmed: hold where it is
            sample = rx.sample
            th_c, w_c = self.coupling.reference(sample, new, theta_rad, self.omega_rad_s, self.tau_hat_nm, dt)
            self._window = self.coupling.torque_window(theta_rad, self.omega_rad_s)
            if self.machine.joined:  # entering ``ok`` (or a new coupling): glide onto the master
                self.glide.start(self.held_rad - th_c, now_s)
            g, dg = self.glide.value(now_s)
            target = th_c + g
            # Whatever arrives, the reference moves no faster than max_rate; and no faster than the
            # master itself moves (its sent speed, the coupling's and the glide's) plus the resume
            # speed and one encoder count. Samples held back for a while and then delivered together
            # (a flooded or congested receiver, a hiccup shorter than the watchdog's margin) would
            # otherwise make the reference catch up all that motion in one tick; it catches up at
            # the resume speed instead. Normal running never reaches the bound (the master's step
            # exceeds its speed x period by at most 0.05 deg, under a count).
            pace = max(abs(sample.omega_rad_s), abs(w_c)) + abs(dg)
            step = min(self._max_rate * dt, (pace + self._catch_up_rate) * dt + self._quantum)
            if abs(target - self.held_rad) > step:
                target = self.held_rad + math.copysign(step, target - self.held_rad)
                self.catch_ups += 1
            if abs(target) > self._theta_max:  # and it stays inside the workspace
                target = math.copysign(self._theta_max, target)
                self.ref_limited += 1
            self.held_rad = target
            rate = w_c + dg
            if self.arming.state == ALIGNING and g == 0.0 and sample.armed != ARMING_CODE[DISARMED]:
                self.arming.aligned(now_s, math.degrees(theta_rad - th_c))
        dp = self._actuate(self.svf.step(self.held_rad, rate, dt), dt)
        self._watch(now_s, dt)
        return self._output(dp, now_s)
