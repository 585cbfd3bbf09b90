"""External-torque observers: the paper's AFOB and the NDO and RTOB baselines.

All estimate tau_d of ``J theta'' + C theta' + K theta = tau - tau_d`` on the nominal model, from
the torque the measured pressures imply and the encoder. They share one interface,
``reset()`` and ``step(sample, dt) -> tau_hat``, so each side can run all three on the same data
and feed any one of them to its controller.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Protocol

from .filters import KalmanVelocity, kalman_reset, kalman_step
from .kernels import State, jitable, state_field
from .model import NominalParams
from .params import Params, param


class JointSample:
    """What an observer sees each tick.

    Attributes:
        theta_rad: Encoder angle.
        omega_rad_s: Filtered velocity (backward difference + low-pass).
        tau_nm: Actuator torque from the measured pressures (nominal K_tau).
    """

    __slots__ = ("theta_rad", "omega_rad_s", "tau_nm")

    def __init__(self, theta_rad: float, omega_rad_s: float, tau_nm: float) -> None:
        self.theta_rad = theta_rad
        self.omega_rad_s = omega_rad_s
        self.tau_nm = tau_nm


class Observer(Protocol):
    """An external-torque observer."""

    def reset(self, tau0_nm: float = 0.0) -> None:
        """Return to the initial state, the estimate starting at ``tau0_nm``."""
        ...

    def step(self, sample: JointSample, dt: float) -> float:
        """Advance one control period; returns tau_hat_d [N m]."""
        ...


@dataclasses.dataclass(frozen=True)
class AfobParams(Params):
    """Adaptive force observer, paper eqs. 8-22 and Sec. IV-A."""

    m: float = param(
        0.1, 0, 10, lo_open=True, unit="s", doc="filter constant of eq. 11, paper Sec. IV-A", live="afob.m"
    )
    a: float = param(10.0, 0, 1e4, lo_open=True, unit="1/s", doc="forgetting rate of eqs. 15-18", live="afob.a")
    kappa0: float = param(0.1, 0, 1e6, lo_open=True, unit="", doc="initial adaptive gain kappa(0)", live="afob.kappa0")
    eta: float = param(0.0, 0, 1e3, unit="", doc="weight of Gamma_2 in eq. 22 (paper uses 0)", live="afob.eta")
    delta: float = param(
        10.0,
        0,
        1e4,
        lo_open=True,
        unit="1/s",
        doc="adaptation gain of eq. 22 (the paper's lambda_i = 10)",
        live="afob.delta",
    )


#: The bounds :func:`afob_stability` checks, per field, in words (shown beside the gains).
AFOB_STABILITY = {
    "m": "m >= the period",
    "a": "a < 1 / the period",
    "delta": "period * delta * (1 + eta * a) <= 1",
    "eta": "period * delta * (1 + eta * a) <= 1",
}


def afob_stability(p: AfobParams, dt: float) -> list[tuple[str, str]]:
    """Where forward Euler at the period ``dt`` would make the AFOB diverge: (field, reason) pairs.

    The filters of eqs. 11 and 15-18 are first-order lags stepped by forward Euler: monotone while
    ``dt/m <= 1``, and ``a dt < 1`` keeps kappa^-1 positive. The estimate (eq. 22) follows
    ``tau_hat <- tau_hat - dt delta kappa ((Upsilon1 + eta sigma*^2) tau_hat - ...)``, a first-order
    recursion whose gain per step is ``dt delta kappa (Upsilon1 + eta sigma*^2)``. Upsilon1 and
    kappa^-1 integrate the same sigma*^2 at the same rate a, kappa^-1 from 1/kappa0 above it, so
    ``kappa Upsilon1 <= 1`` always; and kappa settles at a / sigma*^2, which makes the eta term
    ``eta a``. The project requires the gain to stay at most 1 (no sign flip per step):
    ``dt delta (1 + eta a) <= 1``. Measured in the simulated contact runs at 5 ms: eta 1.9 (gain
    1.0) stable, eta 4 (2.05) diverges; delta 200 (1.0) stable, delta 1e4 diverges; at the paper's
    values the gain is 0.05.
    """
    out: list[tuple[str, str]] = []
    ms = f"{dt * 1e3:g} ms"
    if dt / p.m > 1.0:
        out.append(("m", f"{p.m:g} s is below the period {ms}: its forward-Euler filter diverges (need m >= {dt:g})"))
    if p.a * dt >= 1.0:
        out.append(("a", f"{p.a:g} 1/s is too fast for {ms} (need a < {1.0 / dt:g})"))
    gain = dt * p.delta * (1.0 + p.eta * p.a)
    if gain > 1.0:
        out.append(
            (
                "delta",
                f"{p.delta:g} with eta {p.eta:g} gives an adaptation gain {gain:.3g} per step at {ms} "
                f"(at most 1: delta <= {1.0 / (dt * (1.0 + p.eta * p.a)):.4g} here)",
            )
        )
    return out


# the AFOB's state: sigma*, Lambda*, x2*, Upsilon1, Upsilon2, kappa^-1, tau_hat
ASIG, ALAM, AX2, AUPS1, AUPS2, AKINV, ATAU = range(7)
# its constants: m, a, eta, delta, and the nominal model's J, C, K
AM, AA, AETA, ADELTA, AJ, AC, AK, AKAPPA0 = range(8)


@jitable
def afob_step(c: tuple[float, ...], s: State, x1: float, x2: float, tau_nm: float, dt: float) -> float:
    """:meth:`Afob.step` on its constants and state; returns tau_hat_d [N m]."""
    mbar = c[AJ]
    sigma = -1.0 / mbar
    lam = (tau_nm - c[AC] * x2 - c[AK] * x1) / mbar
    # Quantities at time k (explicit Euler uses them to move to k+1).
    sig_f, lam_f, x2_f = s[ASIG], s[ALAM], s[AX2]
    m = c[AM]
    q = (x2 - x2_f) / m - lam_f  # ~ sigma* tau_d on the invariant manifold (eq. 12)
    tau_hat, ups1, ups2, kinv = s[ATAU], s[AUPS1], s[AUPS2], s[AKINV]
    gamma1 = ups1 * tau_hat - ups2
    gamma2 = sig_f * sig_f * tau_hat - sig_f * q
    kappa = 1.0 / kinv if kinv > 0.0 else math.inf  # non-finite: the bank restarts it
    a = c[AA]
    s[ATAU] = tau_hat + dt * (-c[ADELTA] * kappa * (gamma1 + c[AETA] * gamma2))
    s[AUPS1] = ups1 + dt * (-a * ups1 + sig_f * sig_f)
    s[AUPS2] = ups2 + dt * (-a * ups2 + sig_f * q)
    s[AKINV] = kinv + dt * (-a * kinv + sig_f * sig_f)
    s[ASIG] = sig_f + dt * (sigma - sig_f) / m
    s[ALAM] = lam_f + dt * (lam - lam_f) / m
    s[AX2] = x2_f + dt * (x2 - x2_f) / m
    return s[ATAU]


@jitable
def afob_reset(c: tuple[float, ...], s: State, tau0_nm: float) -> None:
    """:meth:`Afob.reset` on its constants and state."""
    s[ASIG] = s[ALAM] = s[AX2] = s[AUPS1] = s[AUPS2] = 0.0
    s[AKINV] = 1.0 / c[AKAPPA0]
    s[ATAU] = tau0_nm


class Afob:
    """Adaptive force observer (eqs. 8-22), forward-Euler at the control period.

    kappa^-1 is integrated as ``(kappa^-1)' = -a kappa^-1 + sigma*^2`` (eq. 17 rewritten; eq. 18
    prints kappa0 where kappa0^-1 is meant). The arithmetic is :func:`afob_step` on ``c`` and ``s``.
    """

    def __init__(self, params: AfobParams = AfobParams(), nominal: NominalParams = NominalParams()) -> None:
        self.p = params
        self.mbar, self.cbar, self.kbar = nominal.j_kgm2, nominal.c_nms, nominal.k_nm
        self.c = (
            float(params.m),
            float(params.a),
            float(params.eta),
            float(params.delta),
            float(self.mbar),
            float(self.cbar),
            float(self.kbar),
            float(params.kappa0),
        )
        self.s = [0.0] * 7
        self.reset()

    sig_f = state_field(ASIG)
    lam_f = state_field(ALAM)
    x2_f = state_field(AX2)
    ups1 = state_field(AUPS1)
    ups2 = state_field(AUPS2)
    kinv = state_field(AKINV)
    tau_hat = state_field(ATAU)

    def reset(self, tau0_nm: float = 0.0) -> None:
        """Back to the initial state, the estimate starting at ``tau0_nm``."""
        afob_reset(self.c, self.s, tau0_nm)

    def step(self, sample: JointSample, dt: float) -> float:
        return afob_step(self.c, self.s, sample.theta_rad, sample.omega_rad_s, sample.tau_nm, dt)


# InverseModelLowPass's state: tau_hat, the previous velocity, whether there is one, the period, the pole
LTAU, LWPREV, LPRIMED, LDT, LA = range(5)


@jitable
def lowpass_step(
    c: tuple[float, ...], s: State, tau_nm: float, theta_rad: float, omega_rad_s: float, dt: float
) -> float:
    """:meth:`InverseModelLowPass.step` on its constants (g, J, C, K) and state; returns tau_hat."""
    if dt != s[LDT]:
        s[LA] = math.exp(-c[0] * dt)
        s[LDT] = dt
    w_prev = s[LWPREV] if s[LPRIMED] != 0.0 else omega_rad_s
    s[LWPREV] = omega_rad_s
    s[LPRIMED] = 1.0
    u = tau_nm - c[2] * omega_rad_s - c[3] * theta_rad - c[1] * (omega_rad_s - w_prev) / dt
    a = s[LA]
    s[LTAU] = a * s[LTAU] + (1.0 - a) * u
    return s[LTAU]


@jitable
def lowpass_reset(s: State, tau0_nm: float) -> None:
    """:meth:`InverseModelLowPass.reset` on its state."""
    s[LTAU], s[LWPREV], s[LPRIMED] = tau0_nm, 0.0, 0.0


class InverseModelLowPass:
    """The discretisation NDO and RTOB share: a first-order low-pass of the inverse model.

    ``tau_hat_k = a tau_hat_{k-1} + (1 - a)(tau_k - C w_k - K theta_k - M (w_k - w_{k-1}) / Ts)``
    with ``a = exp(-g Ts)``: the low-pass g/(s + g) of tau_d = tau - C w - K theta - M w'. The
    pole is exact at any g Ts; the acceleration is the backward difference of the velocity. (An
    exact zero-order hold of the combined input ``tau - C w - K theta + g M w``, the textbook RTOB
    realisation, scales the inertial term by g Ts a / (1 - a): 0.37 at g Ts = 1.75, which is why it
    is not used.) The first step has no previous velocity and takes the acceleration as zero.
    The arithmetic is :func:`lowpass_step`.
    """

    __slots__ = ("g", "mbar", "cbar", "kbar", "c", "s")

    def __init__(self, gain_rad_s: float, nominal: NominalParams) -> None:
        self.g = gain_rad_s
        self.mbar, self.cbar, self.kbar = nominal.j_kgm2, nominal.c_nms, nominal.k_nm
        self.c = (float(gain_rad_s), float(self.mbar), float(self.cbar), float(self.kbar))
        self.s = [0.0, 0.0, 0.0, -1.0, 0.0]

    tau_hat = state_field(LTAU)

    def reset(self, tau0_nm: float = 0.0) -> None:
        """Back to the initial state, the estimate starting at ``tau0_nm``."""
        lowpass_reset(self.s, tau0_nm)

    def step(self, tau_nm: float, theta_rad: float, omega_rad_s: float, dt: float) -> float:
        """Advance one period with this tick's torque, angle and velocity; returns tau_hat [N m]."""
        return lowpass_step(self.c, self.s, tau_nm, theta_rad, omega_rad_s, dt)


@dataclasses.dataclass(frozen=True)
class NdoParams(Params):
    """Nonlinear disturbance observer (Chen), paper ref. [33]."""

    gain: float = param(
        10.0, 0, 1e4, lo_open=True, unit="1/s", doc="observer gain L_h = L_e, paper Sec. IV-A", live="ndo.gain"
    )


class Ndo:
    """Chen-style NDO, tau_hat' = L (tau_d - tau_hat), on the encoder's filtered velocity.

    Discretised as :class:`InverseModelLowPass` with g = L.
    """

    def __init__(self, params: NdoParams = NdoParams(), nominal: NominalParams = NominalParams()) -> None:
        self.p = params
        self.core = InverseModelLowPass(params.gain, nominal)

    @property
    def tau_hat(self) -> float:
        return float(self.core.s[LTAU])

    def reset(self, tau0_nm: float = 0.0) -> None:
        """Back to the initial state, the estimate starting at ``tau0_nm``."""
        self.core.reset(tau0_nm)

    def step(self, sample: JointSample, dt: float) -> float:
        return self.core.step(sample.tau_nm, sample.theta_rad, sample.omega_rad_s, dt)


@dataclasses.dataclass(frozen=True)
class RtobParams(Params):
    """Reaction-torque observer with a Kalman velocity, paper ref. [35]."""

    cutoff_rad_s: float = param(
        350.0, 0, 1e5, lo_open=True, unit="rad/s", doc="observer cut-off beta, paper Sec. IV-A", live="rtob.cutoff"
    )
    sigma_a_rad_s2: float = param(
        1.0, 0, 1e5, lo_open=True, unit="rad/s^2", doc="Kalman process noise (white acceleration)", live="rtob.sigma_a"
    )


class Rtob:
    """RTOB: the low-pass g/(s + g) of tau - C w - K theta - M w', w from a Kalman filter.

    Discretised as :class:`InverseModelLowPass` with g = the cut-off. At 350 rad/s and these
    plants it is an estimator to compare: driving a controller with it is unstable in the loop
    (see :func:`observer_warning`).
    """

    def __init__(
        self,
        params: RtobParams = RtobParams(),
        nominal: NominalParams = NominalParams(),
        encoder_quantum_rad: float = 2 * math.pi / 4096,
    ) -> None:
        self.p = params
        self.kf = KalmanVelocity(params.sigma_a_rad_s2, encoder_quantum_rad)
        self.core = InverseModelLowPass(params.cutoff_rad_s, nominal)

    @property
    def tau_hat(self) -> float:
        return float(self.core.s[LTAU])

    def reset(self, tau0_nm: float = 0.0) -> None:
        """Back to the initial state, the estimate starting at ``tau0_nm``."""
        self.kf.reset()
        self.core.reset(tau0_nm)

    def step(self, sample: JointSample, dt: float) -> float:
        w = self.kf.step(sample.theta_rad, dt)
        return self.core.step(sample.tau_nm, sample.theta_rad, w, dt)


def observer_warning(controller: str, observer: str) -> str | None:
    """One line warning when a known-unstable observer is chosen to drive a control law, else None.

    The RTOB at its 350 rad/s cut-off, compensated by FNTSMC (the only law here that feeds the
    estimate back), makes the loop unstable with these plants: in the simulated contact runs the
    slave bounces off the wall about a hundred times. It stays selectable, as a comparison.
    """
    if observer == "rtob" and controller == "fntsmc":
        return (
            "warning: the RTOB (350 rad/s) driving FNTSMC is unstable in the loop with these plants "
            "(expect oscillation and repeated wall contacts); it is meant as an estimator to compare"
        )
    return None


OBSERVERS = ("afob", "ndo", "rtob")


@dataclasses.dataclass(frozen=True)
class ObserverParams(Params):
    """The three observers' parameters on one side."""

    afob: AfobParams = AfobParams()
    ndo: NdoParams = NdoParams()
    rtob: RtobParams = RtobParams()


# the bank's estimates, in OBSERVERS' order
B_AFOB, B_NDO, B_RTOB = range(3)


@jitable
def bank_step(
    ac: tuple[float, ...],
    as_: State,
    nc: tuple[float, ...],
    ns: State,
    kc: tuple[float, float],
    ks: State,
    rc: tuple[float, ...],
    rs: State,
    est: State,
    theta: float,
    omega: float,
    tau: float,
    dt: float,
) -> None:
    """:meth:`ObserverBank.step`: every observer on the same sample, the estimates into ``est``."""
    est[B_AFOB] = afob_step(ac, as_, theta, omega, tau, dt)
    est[B_NDO] = lowpass_step(nc, ns, tau, theta, omega, dt)
    w = kalman_step(kc[0], kc[1], ks, theta, dt)
    est[B_RTOB] = lowpass_step(rc, rs, tau, theta, w, dt)


@jitable
def bank_recover(
    ac: tuple[float, ...], as_: State, ns: State, kc: tuple[float, float], ks: State, rs: State, est: State
) -> int:
    """:meth:`ObserverBank.recover`: restart every observer whose estimate is not finite; how many."""
    bad = 0
    if not math.isfinite(est[B_AFOB]):
        afob_reset(ac, as_, 0.0)
        est[B_AFOB] = 0.0
        bad += 1
    if not math.isfinite(est[B_NDO]):
        lowpass_reset(ns, 0.0)
        est[B_NDO] = 0.0
        bad += 1
    if not math.isfinite(est[B_RTOB]):
        kalman_reset(kc[1], ks)
        lowpass_reset(rs, 0.0)
        est[B_RTOB] = 0.0
        bad += 1
    return bad


class Estimates:
    """The bank's estimates by observer name (a view of its ``est`` list)."""

    __slots__ = ("est",)

    def __init__(self, est: State) -> None:
        self.est = est

    def __getitem__(self, name: str) -> float:
        return float(self.est[OBSERVERS.index(name)])

    def __setitem__(self, name: str, x: float) -> None:
        self.est[OBSERVERS.index(name)] = x

    def keys(self) -> tuple[str, ...]:
        return OBSERVERS

    def values(self) -> list[float]:
        return [float(x) for x in self.est]

    def items(self) -> list[tuple[str, float]]:
        return list(zip(OBSERVERS, self.values(), strict=True))

    def __iter__(self) -> Any:
        return iter(OBSERVERS)

    def __len__(self) -> int:
        return len(OBSERVERS)


class ObserverBank:
    """All three observers stepped on the same samples, so their estimates compare on equal data
    (:func:`bank_step`)."""

    def __init__(self, params: ObserverParams, nominal: NominalParams, encoder_quantum_rad: float) -> None:
        self.afob = Afob(params.afob, nominal)
        self.ndo = Ndo(params.ndo, nominal)
        self.rtob = Rtob(params.rtob, nominal, encoder_quantum_rad)
        self.est = [0.0, 0.0, 0.0]
        self.estimates = Estimates(self.est)

    def kernel_args(self) -> tuple[Any, ...]:
        """What :func:`bank_step` takes before the sample: every observer's constants and state."""
        kf = self.rtob.kf
        return (
            self.afob.c,
            self.afob.s,
            self.ndo.core.c,
            self.ndo.core.s,
            (kf.sigma_a, kf.r),
            kf.s,
            self.rtob.core.c,
            self.rtob.core.s,
            self.est,
        )

    def reset(self, start: dict[str, float] | None = None) -> None:
        """Reset every observer, each estimate starting at ``start[name]`` (default 0)."""
        start = start or {}
        self.afob.reset(start.get("afob", 0.0))
        self.ndo.reset(start.get("ndo", 0.0))
        self.rtob.reset(start.get("rtob", 0.0))
        self.est[:] = [start.get(n, 0.0) for n in OBSERVERS]

    def recover(self) -> int:
        """Restart every observer whose estimate is not finite (from 0); how many were."""
        a, as_, _, ns, kc, ks, _, rs, est = self.kernel_args()
        return bank_recover(a, as_, ns, kc, ks, rs, est)

    def step(self, sample: JointSample, dt: float) -> Estimates:
        """Step every observer; returns name -> tau_hat [N m] (the same view, updated)."""
        a, as_, n, ns, kc, ks, r, rs, est = self.kernel_args()
        bank_step(a, as_, n, ns, kc, ks, r, rs, est, sample.theta_rad, sample.omega_rad_s, sample.tau_nm, dt)
        return self.estimates
