"""The plant interface and the simulated APAM rig behind it.

A station only ever sees a :class:`Plant`: it sends a pressure difference and gets back what a
DAQ card would give (encoder angle, two pressures). :class:`SimulatedAPAM` is the rig this project
ships; a real driver for the paper's PCI-1711 and PCI-QUAD04 cards would be another implementation.

The simulated rig is deliberately *not* the nominal model of ``model.py``. It has what the control
laws do not know (docs/design.md, simulated rig): muscle coefficients from the actual pressures (scaled off
the nominal by ``muscle_*_factor`` in a study of plant uncertainty; 1 by default), a first-order
pressure-regulator lag per muscle (faster filling than exhausting), smoothed Coulomb friction, an
inertia mismatch, valve limits, encoder and pressure quantisation, and the pressure command held
over the control period. Pressures follow their exact exponential (the command is held), and the
joint is integrated with fixed-step RK4 substeps, finer while a stiff load is engaged.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Protocol, runtime_checkable

import numpy as np

from . import kernels
from .environment import HeldIntent, Intent, Load, NoLoad, Operator, OperatorParams, Wall
from .kernels import cmax as _max
from .kernels import cmin as _min
from .kernels import jitable
from .link import Clock
from .model import NominalParams
from .params import Params, param
from .scenarios import Scenario


@dataclasses.dataclass(frozen=True)
class RigParams(Params):
    """How the simulated rig differs from the nominal model."""

    inertia_factor: float = param(
        1.0, 0.1, 10, unit="", doc="actual / nominal inertia (+10 % master, -10 % slave by default)"
    )
    t_fill_s: float = param(0.027, 0, 1, lo_open=True, unit="s", doc="regulator lag while filling, VPPM step response")
    t_exhaust_s: float = param(0.033, 0, 1, lo_open=True, unit="s", doc="regulator lag while exhausting")
    muscle_k_factor: float = param(1.0, 0.1, 10, unit="", doc="actual / nominal muscle spring coefficients k1, k0")
    muscle_b_factor: float = param(1.0, 0.1, 10, unit="", doc="actual / nominal muscle damping coefficients b1, b0")
    muscle_f_factor: float = param(1.0, 0.1, 10, unit="", doc="actual / nominal muscle contraction force f1")
    coulomb_nm: float = param(0.05, 0, 10, unit="N m", doc="Coulomb friction the model leaves out")
    coulomb_v_rad_s: float = param(0.02, 0, 10, lo_open=True, unit="rad/s", doc="tanh smoothing speed of the friction")
    encoder_counts: int = param(
        4096,
        0,
        1 << 24,
        integer=True,
        unit="counts/rev",
        doc="1024 pulses x4 quadrature (E40H12-1024); 0 = no quantisation",
    )
    pressure_bits: int = param(12, 0, 24, integer=True, unit="bit", doc="PCI-1711 12-bit inputs; 0 = no quantisation")
    pressure_span_bar: float = param(10.0, 0, 100, lo_open=True, unit="bar", doc="pressure sensor span 0..10 bar")
    h_max_s: float = param(0.0025, 1e-7, 0.1, unit="s", doc="largest RK4 substep in free motion")
    h_contact_s: float = param(
        0.001, 1e-7, 0.1, unit="s", doc="largest RK4 substep while a contact load may be engaged (its branch switches)"
    )
    contact_steps_per_period: float = param(
        0.2, 1e-3, 1, unit="", doc="RK4 substep x fastest load rate while a load is engaged"
    )


class Measurement:
    """What a station may know of its arm at one instant: what the DAQ card reads.

    Attributes:
        theta_rad: Encoder angle (quantised).
        p1_bar: Measured pressure of muscle 1 (quantised).
        p2_bar: Measured pressure of muscle 2 (quantised).
        t_s: When it was read, on the clock the plant was given [s].
    """

    __slots__ = ("theta_rad", "p1_bar", "p2_bar", "t_s")

    def __init__(self, theta_rad: float, p1_bar: float, p2_bar: float, t_s: float = 0.0) -> None:
        self.theta_rad = theta_rad
        self.p1_bar = p1_bar
        self.p2_bar = p2_bar
        self.t_s = t_s


class Truth:
    """The simulated rig's true state (not available on a real rig)."""

    __slots__ = ("theta_rad", "omega_rad_s", "tau_ext_nm", "p1_bar", "p2_bar")

    def __init__(self, theta_rad: float, omega_rad_s: float, tau_ext_nm: float, p1_bar: float, p2_bar: float) -> None:
        self.theta_rad = theta_rad
        self.omega_rad_s = omega_rad_s
        self.tau_ext_nm = tau_ext_nm
        self.p1_bar = p1_bar
        self.p2_bar = p2_bar


class Plant(Protocol):
    """An APAM joint as a station sees it: a real rig's DAQ driver, or the simulated rig.

    A station reads once per tick and commands once per tick; the plant applies the last command
    until the next (sample and hold). That is all a driver implements; what only a simulated arm
    has is :class:`Simulated`.
    """

    def connect(self) -> None:
        """Open the device (or reset the simulation) and start holding the balanced command."""
        ...

    def read(self) -> Measurement:
        """Sample the sensors now."""
        ...

    def command(self, delta_p_bar: float) -> float:
        """Set the antagonistic pressure difference; returns the value actually applied (clamped)."""
        ...

    def close(self) -> None:
        """Leave the valves balanced and release the device."""
        ...


@runtime_checkable
class Simulated(Protocol):
    """What a simulated (or recorded) arm has beyond :class:`Plant`: ``world``, its surroundings
    (the wall on the slave, the operator's hand on the master; None when it has none), and the
    true state. A real rig has neither: its world is physical and its truth unknown."""

    world: SimWorld | None

    def truth(self) -> Truth | None:
        """The true state, for metrics and tests."""
        ...


def simulated(plant: Plant) -> Simulated | None:
    """``plant``'s simulated extras, or None for a real rig's driver."""
    return plant if isinstance(plant, Simulated) else None


class Shifted:
    """``intent`` with its time starting at ``t0_s`` (the compiled loop reads both)."""

    __slots__ = ("intent", "t0_s")

    def __init__(self, intent: Intent, t0_s: float) -> None:
        self.intent, self.t0_s = intent, t0_s

    def __call__(self, t_s: float) -> tuple[float, float]:
        return self.intent(t_s - self.t0_s)


class SimWorld:
    """What surrounds a simulated arm, set per scenario: the wall on the slave, the operator's
    hand on the master. A controller never sees it; records read :meth:`intent_rad` from it."""

    def __init__(self, plant: SimulatedAPAM, operator: OperatorParams) -> None:
        self._plant = plant
        self._operator = operator
        self.load: Load = plant.load
        self.hand: HeldIntent | None = None

    def start(self, scenario: Scenario, side: str) -> None:
        """Put in place what ``scenario`` has around ``side``'s arm, its time starting now."""
        p = self._plant
        self.hand = None
        if side == "master" and scenario.intent is not None:
            intent = scenario.intent
            if isinstance(intent, HeldIntent):  # manual: the hand starts where the arm is, aims home
                intent = self.hand = HeldIntent(0.0)
                self.hand.value_rad = p.theta
            t0 = p.t_s  # the rig's own time base
            load: Load = Operator(self._operator, Shifted(intent, t0))
        elif side == "slave" and scenario.wall is not None:
            load = Wall(scenario.wall)
        else:
            load = NoLoad()
        self.load = p.load = load

    def move_hand(self, angle_rad: float) -> None:
        """Where the operator's hand should go (manual scenario only).

        Raises:
            ValueError: No settable hand: not the master, or not the manual scenario.
        """
        if self.hand is None:
            raise ValueError("the hand can only be moved in the manual scenario")
        self.hand.target_rad = angle_rad

    def intent_rad(self) -> float:
        """The angle the operator's hand wants now (NaN where there is no hand)."""
        return self.load.intent_rad if isinstance(self.load, Operator) else math.nan


@jitable
def quantise(x: float, step: float, inv: float) -> float:
    """``x`` to the nearest multiple of ``step`` (``inv`` = 1 / step; ties to even; step 0: ``x``)."""
    if step <= 0.0:
        return x
    return round(x * inv) * step


@jitable
def sensors(c: tuple[float, ...], theta: float, p1: float, p2: float) -> tuple[float, float, float]:
    """The rig's encoder and pressure sensors (:data:`SENSOR` constants: the encoder's count and its
    inverse, the pressure step and its inverse, the span): what :meth:`SimulatedAPAM.sample` reads."""
    span = c[4]
    p1 = 0.0 if p1 < 0.0 else span if p1 > span else p1
    p2 = 0.0 if p2 < 0.0 else span if p2 > span else p2
    return quantise(theta, c[0], c[1]), quantise(p1, c[2], c[3]), quantise(p2, c[2], c[3])


@jitable
def valve(delta_p_bar: float, lim: float) -> float:
    """The command a rig applies: clamped to its limit, NaN never (:meth:`SimulatedAPAM.command`)."""
    return 0.0 if delta_p_bar != delta_p_bar else _min(_max(delta_p_bar, -lim), lim)


class SimulatedAPAM:
    """The simulated rig (see module docstring), a :class:`Plant`. Not thread-safe; one owner.

    Given a clock, :meth:`read` first advances the physics to the clock's time under the held
    command, at most ``max_advance_s`` at once (after a stall of the process that owns it, the
    rig resumes instead of integrating the whole gap). :meth:`step` is the integrator itself,
    for tests and reference integrators that drive it directly.
    """

    def __init__(
        self,
        nominal: NominalParams = NominalParams(),
        rig: RigParams = RigParams(),
        load: Load | None = None,
        *,
        clock: Clock | None = None,
        max_advance_s: float = math.inf,
        operator: OperatorParams = OperatorParams(),
        compiled: bool | None = None,
    ) -> None:
        self.nominal = nominal
        self.rig = rig
        self.load: Load = load if load is not None else NoLoad()
        self.clock = clock
        self.max_advance_s = max_advance_s
        self._dp = 0.0
        self._last_read_s = 0.0
        m, r = nominal.muscle, nominal.r_m
        self._j = nominal.j_kgm2 * rig.inertia_factor
        fk, fb, ff = rig.muscle_k_factor, rig.muscle_b_factor, rig.muscle_f_factor  # 1.0: the nominal, exactly
        self._rf1 = r * m.f1 * ff
        self._c0 = nominal.zeta_nms + 2 * r * r * m.b0 * fb
        self._c1 = r * r * m.b1 * fb
        self._k0 = 2 * r * r * m.k0 * fk
        self._k1 = r * r * m.k1 * fk
        q_theta = 2 * math.pi / rig.encoder_counts if rig.encoder_counts else 0.0
        span = rig.pressure_span_bar
        levels = (1 << rig.pressure_bits) - 1 if rig.pressure_bits else 0
        q_p = span / levels if levels else 0.0
        inv = (1.0 / q_theta if q_theta > 0.0 else 0.0), (1.0 / q_p if q_p > 0.0 else 0.0)
        #: the sensors' constants (:func:`sensors`)
        self.sensor_c = (float(q_theta), inv[0], float(q_p), inv[1], float(span))
        self._kernel = kernels.rig_advance(compiled)
        self._compiled_kernel = self._kernel is not kernels.advance
        # the kernel's hand argument when the load is not a hand
        self._no_hand: Any = np.zeros((1, 8)) if self._compiled_kernel else [(0.0,) * 8]
        self._consts_load: Load | None = None
        self._consts: tuple[int, tuple[float, ...]] = (kernels.FREE, ())
        self.reset()
        self.world: SimWorld | None = SimWorld(self, operator)
        if self._compiled_kernel:  # numba compiles at the first call: now, not in a tick (a pure function)
            kind, c = self._constants()
            self._kernel(kind, c, self._no_hand, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1e-3)

    def reset(self) -> Measurement:
        p0 = self.nominal.p0_bar
        self.t_s = 0.0
        self.theta = 0.0
        self.omega = 0.0
        self.p1 = p0
        self.p2 = p0
        self.tau_ext = self.load.torque(0.0, 0.0, 0.0)
        return self.sample()

    def connect(self) -> None:
        self.reset()
        self._dp = 0.0
        self._last_read_s = self.clock.now() if self.clock is not None else 0.0

    def read(self) -> Measurement:
        if self.clock is None:
            return self.sample()
        now = self.clock.now()
        elapsed = min(now - self._last_read_s, self.max_advance_s)
        self._last_read_s = now
        if elapsed > 0.0:
            self._advance(self._dp, 0.0, elapsed)
        m = self.sample()
        m.t_s = now
        return m

    def sample(self) -> Measurement:
        """The sensors as they are now, without advancing (stamped with the rig's own time)."""
        return Measurement(*sensors(self.sensor_c, self.theta, self.p1, self.p2), self.t_s)

    def command(self, delta_p_bar: float) -> float:
        dp = valve(delta_p_bar, self.nominal.dp_max_bar)
        self._dp = dp
        return dp

    def close(self) -> None:
        self._dp = 0.0

    def truth(self) -> Truth:
        return Truth(self.theta, self.omega, self.tau_ext, self.p1, self.p2)

    def valve_commands(self, delta_p_bar: float) -> tuple[float, float]:
        """Clamped muscle pressure commands P0 +- dP [bar] (for the reference integrators; the
        kernel clamps the same way inside :func:`bilateral.kernels.advance`)."""
        n = self.nominal
        lim = n.dp_max_bar
        dp = lim if delta_p_bar > lim else -lim if delta_p_bar < -lim else delta_p_bar
        if dp != dp:  # NaN never reaches the valves
            dp = 0.0
        lo, hi = n.p_min_bar, n.p_max_bar
        pc1, pc2 = n.p0_bar + dp, n.p0_bar - dp
        return min(max(pc1, lo), hi), min(max(pc2, lo), hi)

    def accel(self, t_s: float, theta: float, omega: float, p1: float, p2: float, tau_const: float) -> float:
        """Joint acceleration of the rig [rad/s^2], written out for the reference integrators
        (``bilateral/reference.py``): the same dynamics as the kernel's, stated independently, so the
        test of the RK4 kernel against Radau compares two statements of them."""
        ps = p1 + p2
        tau = (
            self._rf1 * (p1 - p2)
            - (self._c0 + self._c1 * ps) * omega
            - (self._k0 + self._k1 * ps) * theta
            - self.rig.coulomb_nm * math.tanh(omega / self.rig.coulomb_v_rad_s)
            - tau_const
            - self.load.torque(t_s, theta, omega)
        )
        return tau / self._j

    def step(self, delta_p_bar: float, tau_external_nm: float, dt_s: float) -> Measurement:
        """Integrate ``dt_s`` under the command ``delta_p_bar`` (and a constant extra torque), then
        read the sensors."""
        self._advance(delta_p_bar, tau_external_nm, dt_s)
        return self.sample()

    def _advance(self, delta_p_bar: float, tau_external_nm: float, dt_s: float) -> None:
        """The integrator behind :meth:`step` and :meth:`read`: one period of
        :func:`bilateral.kernels.advance` (RK4 substeps, the pressures exact, a wall's switching
        instant located within its substep), compiled or plain."""
        kind, c = self._constants()
        tau_c = tau_external_nm if tau_external_nm == tau_external_nm else 0.0
        hand = self._hand_intents(c, dt_s) if kind == kernels.HAND else self._no_hand
        th, om, p1, p2 = self._kernel(
            kind, c, hand, self.theta, self.omega, self.p1, self.p2, float(delta_p_bar), float(tau_c), dt_s
        )
        self.t_s += dt_s
        self.theta, self.omega, self.p1, self.p2 = th, om, p1, p2
        self.tau_ext = tau_c + self.load.torque(self.t_s, th, om)

    def _constants(self) -> tuple[int, tuple[float, ...]]:
        """The kernel's load kind and constants (:data:`bilateral.kernels.N_CONST` floats) for the
        load now in place (rebuilt when the load changes).

        Raises:
            TypeError: A load the rig's kernel does not integrate.
        """
        load = self.load
        if load is not self._consts_load:
            n, rig = self.nominal, self.rig
            theta_w = ke = be = k_h = b_h = 0.0
            if isinstance(load, Wall):
                kind, theta_w, ke, be = kernels.WALL, load.theta_w, load.ke, load.be
            elif isinstance(load, Operator):
                kind, k_h, b_h = kernels.HAND, load.k_h, load.b_h
            elif isinstance(load, NoLoad):
                kind = kernels.FREE
            else:
                raise TypeError(
                    f"the simulated rig integrates a Wall, an Operator or NoLoad, not {type(load).__name__}"
                )
            values = (
                n.p0_bar, n.dp_max_bar, n.p_min_bar, n.p_max_bar, rig.t_fill_s, rig.t_exhaust_s,
                self._rf1, self._c0, self._c1, self._k0, self._k1, rig.coulomb_nm, rig.coulomb_v_rad_s, self._j,
                rig.h_max_s, rig.h_contact_s, rig.contact_steps_per_period, theta_w, ke, be, k_h, b_h,
            )  # fmt: skip
            self._consts = (kind, tuple(float(v) for v in values))
            self._consts_load = load
        return self._consts

    def _hand_intents(self, c: tuple[float, ...], dt_s: float) -> Any:
        """The hand's intended angle and rate at every RK4 stage of the next period, asked in the
        order the stages run (a held intent's slew advances as it is asked): one row of 8 per
        substep, an array for the compiled kernel, lists for the plain one (faster in Python)."""
        assert isinstance(self.load, Operator)
        intent = self.load.intent
        n = kernels.substeps(kernels.HAND, c, self.theta, self.omega, dt_s)
        h = dt_s / n
        t0 = self.t_s
        rows = []
        for i in range(n):
            ti = i * h
            tm, te = ti + 0.5 * h, ti + h
            rows.append((*intent(t0 + ti), *intent(t0 + tm), *intent(t0 + tm), *intent(t0 + te)))
        return np.array(rows) if self._compiled_kernel else rows

    def rhs(self, t_s: float, x: list[float], pc1: float, pc2: float, tau_const: float) -> list[float]:
        """Full continuous state derivative [theta, omega, p1, p2] for reference integrators."""
        th, om, p1, p2 = x[0], x[1], x[2], x[3]
        rig = self.rig
        dp1 = (pc1 - p1) / (rig.t_fill_s if pc1 > p1 else rig.t_exhaust_s)
        dp2 = (pc2 - p2) / (rig.t_fill_s if pc2 > p2 else rig.t_exhaust_s)
        return [om, self.accel(t_s, th, om, p1, p2, tau_const), dp1, dp2]
