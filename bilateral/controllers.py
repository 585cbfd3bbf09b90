"""Position controllers: the paper's FNTSMC (eqs. 24-36) and the TSMC and PID baselines.

Each takes a :class:`ControlInput` (measured state, reference with its two derivatives, and the
observer's tau_hat_d) and returns the joint torque [N m]; the station turns it into delta P.
The error sign is e = theta - theta_ref (actual minus desired): the sliding laws only stabilise
with this sign (the paper prints both).
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

from .kernels import State, jitable
from .model import NominalParams
from .params import ConfigError, Params, param


class ControlInput:
    """One tick's inputs to a position controller."""

    __slots__ = ("theta_rad", "omega_rad_s", "ref_rad", "ref_rate", "ref_acc", "tau_hat_nm")

    def __init__(
        self,
        theta_rad: float,
        omega_rad_s: float,
        ref_rad: float,
        ref_rate: float,
        ref_acc: float,
        tau_hat_nm: float,
    ) -> None:
        self.theta_rad = theta_rad
        self.omega_rad_s = omega_rad_s
        self.ref_rad = ref_rad
        self.ref_rate = ref_rate
        self.ref_acc = ref_acc
        self.tau_hat_nm = tau_hat_nm


class Controller(Protocol):
    """A position control law."""

    def reset(self) -> None:
        """Return to the initial state."""
        ...

    def step(self, inp: ControlInput, dt: float) -> float:
        """Joint torque command [N m]."""
        ...


@jitable
def spow(x: float, a: float) -> float:
    """x^[a] = |x|^a sign(x)."""
    if x > 0.0:
        return float(x**a)
    if x < 0.0:
        return -float((-x) ** a)
    return 0.0


@jitable
def sign(x: float) -> float:
    """sign(x) with sign(0) = 0."""
    return 1.0 if x > 0.0 else -1.0 if x < 0.0 else 0.0


@dataclasses.dataclass(frozen=True)
class SmcParams(Params):
    """Fast nonsingular terminal sliding-mode gains, paper Sec. IV-B."""

    lambda_: float = param(
        8.0, 0, 1e4, lo_open=True, unit="1/s^(1-alpha)", doc="surface gain, paper Sec. IV-B", live="lambda"
    )
    alpha: float = param(
        5 / 7,
        0.5,
        1,
        lo_open=True,
        hi_open=True,
        unit="",
        doc="terminal exponent p/q = 5/7; (1/2, 1) avoids the singularity (Remark 1)",
        live="alpha",
    )
    varsigma: float = param(
        1e-4,
        0,
        1,
        lo_open=True,
        unit="rad",
        doc="switch to the quadratic branch below |e| = varsigma, eq. 36",
        live="varsigma",
    )
    nu: float = param(9 / 11, 0, 1, lo_open=True, hi_open=True, unit="", doc="reaching exponent, eq. 27", live="nu")
    epsilon: float = param(0.1, 0, 100, unit="N m", doc="disturbance bound of the switching term", live="epsilon")
    rho1: float = param(10.0, 0, 1e4, unit="1/s", doc="linear reaching gain, acceleration units (times M)", live="rho1")
    rho2: float = param(
        2.0, 0, 1e4, unit="(rad/s)^(1-nu)/s", doc="power reaching gain, acceleration units (times M)", live="rho2"
    )


# FNTSMC's constants: the gains, the nominal model, the quadratic branch's z1 z2, and whether the
# observer's estimate and the reaching law enter (1.0 or 0.0)
SL, SALPHA, SVS, SNU, SEPS, SRHO1, SRHO2, SJ, SC, SK, SZ1, SZ2, SOBS, SREACH = range(14)


@jitable
def surface_term(c: tuple[float, ...], e: float) -> tuple[float, float]:
    """Pi(e) and dPi/de of :class:`Fntsmc`."""
    ae = abs(e)
    lam, alpha = c[SL], c[SALPHA]
    if ae > c[SVS]:
        return lam * spow(e, alpha), lam * alpha * ae ** (alpha - 1.0)
    return lam * (c[SZ1] * e + c[SZ2] * e * ae), lam * (c[SZ1] + 2.0 * c[SZ2] * ae)


@jitable
def fntsmc_step(
    c: tuple[float, ...],
    s: State,
    theta: float,
    omega: float,
    ref: float,
    ref_rate: float,
    ref_acc: float,
    tau_hat: float,
) -> float:
    """:meth:`Fntsmc.step`: the joint torque [N m]; ``s[0]`` keeps the sliding variable."""
    e = theta - ref
    de = omega - ref_rate
    pi, dpi = surface_term(c, e)
    sv = de + pi
    s[0] = sv
    acc_r = ref_acc - dpi * de  # theta_r'' = theta_ref'' - d/dt Pi(e)
    mbar = c[SJ]
    tau = mbar * acc_r + c[SC] * omega + c[SK] * theta - c[SEPS] * sign(sv)
    if c[SREACH] != 0.0:
        tau -= mbar * (c[SRHO1] * sv + c[SRHO2] * spow(sv, c[SNU]))
    if c[SOBS] != 0.0:
        tau += tau_hat
    return tau


class Fntsmc:
    """Fast nonsingular terminal sliding-mode control (paper eqs. 24-36; resolutions in docs/design.md).

    s = e' + Pi(e); Pi(e) = lambda e^[alpha] for |e| > varsigma, and the continuous quadratic
    branch lambda (z1 e + z2 e^2 sign e) inside. theta_r' = theta_ref' - Pi(e) and

        tau = M theta_r'' + C theta' + K theta - eps sign(s) - M (rho1 s + rho2 s^[nu]) + tau_hat.

    With ``use_observer=False`` and rho1 = rho2 = 0 it is the TSMC baseline. The arithmetic is
    :func:`fntsmc_step` on the constants ``c`` (``S*`` indices).
    """

    KIND = 0  # (the law's number in a compiled tick)

    def __init__(
        self,
        params: SmcParams = SmcParams(),
        nominal: NominalParams = NominalParams(),
        use_observer: bool = True,
        reaching: bool = True,
    ) -> None:
        self.p = params
        self.mbar, self.cbar, self.kbar = nominal.j_kgm2, nominal.c_nms, nominal.k_nm
        self.use_observer = use_observer
        self.reaching = reaching
        a, vs = params.alpha, params.varsigma
        self.z1 = (2.0 - a) * vs ** (a - 1.0)
        self.z2 = (a - 1.0) * vs ** (a - 2.0)
        p = params
        self.c = tuple(
            float(x)
            for x in (
                p.lambda_,
                p.alpha,
                p.varsigma,
                p.nu,
                p.epsilon,
                p.rho1,
                p.rho2,
                self.mbar,
                self.cbar,
                self.kbar,
                self.z1,
                self.z2,
                1.0 if use_observer else 0.0,
                1.0 if reaching else 0.0,
            )
        )
        self.st = [0.0]

    @property
    def s(self) -> float:
        """The sliding variable of the last step."""
        return float(self.st[0])

    def reset(self) -> None:
        self.st[0] = 0.0

    def surface_term(self, e: float) -> tuple[float, float]:
        """Pi(e) and dPi/de."""
        return surface_term(self.c, e)

    def step(self, inp: ControlInput, dt: float) -> float:
        return fntsmc_step(
            self.c, self.st, inp.theta_rad, inp.omega_rad_s, inp.ref_rad, inp.ref_rate, inp.ref_acc, inp.tau_hat_nm
        )


@dataclasses.dataclass(frozen=True)
class PidParams(Params):
    """PID baseline, Ziegler-Nichols start, paper Sec. IV-B (error in rad, output in N m)."""

    kp: float = param(3.8, 0, 1e4, unit="N m/rad", doc="proportional gain, paper Sec. IV-B", live="kp")
    ki: float = param(25.0, 0, 1e5, unit="N m/(rad s)", doc="integral gain, paper Sec. IV-B", live="ki")
    kd: float = param(0.15, 0, 1e3, unit="N m s/rad", doc="derivative gain, paper Sec. IV-B", live="kd")
    tau_limit_nm: float = param(13.683, 0, 1e3, lo_open=True, unit="N m", doc="anti-windup limit = K_tau x 3 bar")


@jitable
def pid_step(
    c: tuple[float, ...], s: State, theta: float, omega: float, ref: float, ref_rate: float, dt: float
) -> float:
    """:meth:`Pid.step` on the gains (kp, ki, kd, limit) and ``s[0]``, the integral."""
    kp, ki, kd, lim = c[0], c[1], c[2], c[3]
    e = ref - theta
    de = ref_rate - omega
    unclamped = kp * e + ki * (s[0] + e * dt) + kd * de
    if -lim < unclamped < lim or (unclamped >= lim and e < 0.0) or (unclamped <= -lim and e > 0.0):
        s[0] += e * dt
    tau = kp * e + ki * s[0] + kd * de
    return lim if tau > lim else -lim if tau < -lim else tau


class Pid:
    """PID on e = ref - theta with conditional-integration anti-windup (:func:`pid_step`).

    The integrator is frozen while the output is saturated and the error would push it further.
    """

    KIND = 1  # (the law's number in a compiled tick)

    def __init__(self, params: PidParams = PidParams()) -> None:
        self.p = params
        self.c = (float(params.kp), float(params.ki), float(params.kd), float(params.tau_limit_nm))
        self.st = [0.0]

    @property
    def integral(self) -> float:
        return float(self.st[0])

    def reset(self) -> None:
        self.st[0] = 0.0

    def step(self, inp: ControlInput, dt: float) -> float:
        return pid_step(self.c, self.st, inp.theta_rad, inp.omega_rad_s, inp.ref_rad, inp.ref_rate, dt)


CONTROLLERS = ("fntsmc", "tsmc", "pid")


@dataclasses.dataclass(frozen=True)
class ControllerParams(Params):
    """The controllers' parameters on one side (TSMC shares the surface gains of FNTSMC)."""

    fntsmc: SmcParams = SmcParams()
    pid: PidParams = PidParams()


def make_controller(name: str, params: ControllerParams, nominal: NominalParams) -> Controller:
    """Build the named controller.

    Raises:
        ConfigError: Unknown name.
    """
    if name == "fntsmc":
        return Fntsmc(params.fntsmc, nominal)
    if name == "tsmc":
        return Fntsmc(params.fntsmc, nominal, use_observer=False, reaching=False)
    if name == "pid":
        return Pid(params.pid)
    raise ConfigError("controller", f"{name!r} is not one of: {', '.join(CONTROLLERS)}")
