"""Position controllers: the paper's FNTSMC (eqs. 24-36) and the TSMC and PID baselines.

Each takes a :class:`ControlInput` (measured state, reference with its two derivatives, and the
observer's tau_hat_d) and returns the joint torque [N m]; the station turns it into delta P.
The error sign is e = theta - theta_ref (actual minus desired): the sliding laws only stabilise
with this sign (the paper prints both).
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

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


def spow(x: float, a: float) -> float:
    """x^[a] = |x|^a sign(x)."""
    if x > 0.0:
        return float(x**a)
    if x < 0.0:
        return -float((-x) ** a)
    return 0.0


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


class Fntsmc:
    """Fast nonsingular terminal sliding-mode control (paper eqs. 24-36; resolutions in docs/design.md).

    s = e' + Pi(e); Pi(e) = lambda e^[alpha] for |e| > varsigma, and the continuous quadratic
    branch lambda (z1 e + z2 e^2 sign e) inside. theta_r' = theta_ref' - Pi(e) and

        tau = M theta_r'' + C theta' + K theta - eps sign(s) - M (rho1 s + rho2 s^[nu]) + tau_hat.

    With ``use_observer=False`` and rho1 = rho2 = 0 it is the TSMC baseline.
    """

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
        self.s = 0.0

    def reset(self) -> None:
        self.s = 0.0

    def surface_term(self, e: float) -> tuple[float, float]:
        """Pi(e) and dPi/de."""
        p = self.p
        ae = abs(e)
        if ae > p.varsigma:
            return p.lambda_ * spow(e, p.alpha), p.lambda_ * p.alpha * ae ** (p.alpha - 1.0)
        return p.lambda_ * (self.z1 * e + self.z2 * e * ae), p.lambda_ * (self.z1 + 2.0 * self.z2 * ae)

    def step(self, inp: ControlInput, dt: float) -> float:
        p = self.p
        e = inp.theta_rad - inp.ref_rad
        de = inp.omega_rad_s - inp.ref_rate
        pi, dpi = self.surface_term(e)
        s = de + pi
        self.s = s
        acc_r = inp.ref_acc - dpi * de  # theta_r'' = theta_ref'' - d/dt Pi(e)
        tau = self.mbar * acc_r + self.cbar * inp.omega_rad_s + self.kbar * inp.theta_rad - p.epsilon * sign(s)
        if self.reaching:
            tau -= self.mbar * (p.rho1 * s + p.rho2 * spow(s, p.nu))
        if self.use_observer:
            tau += inp.tau_hat_nm
        return tau


@dataclasses.dataclass(frozen=True)
class PidParams(Params):
    """PID baseline, Ziegler-Nichols start, paper Sec. IV-B (error in rad, output in N m)."""

    kp: float = param(3.8, 0, 1e4, unit="N m/rad", doc="proportional gain, paper Sec. IV-B", live="kp")
    ki: float = param(25.0, 0, 1e5, unit="N m/(rad s)", doc="integral gain, paper Sec. IV-B", live="ki")
    kd: float = param(0.15, 0, 1e3, unit="N m s/rad", doc="derivative gain, paper Sec. IV-B", live="kd")
    tau_limit_nm: float = param(13.683, 0, 1e3, lo_open=True, unit="N m", doc="anti-windup limit = K_tau x 3 bar")


class Pid:
    """PID on e = ref - theta with conditional-integration anti-windup.

    The integrator is frozen while the output is saturated and the error would push it further.
    """

    def __init__(self, params: PidParams = PidParams()) -> None:
        self.p = params
        self.integral = 0.0

    def reset(self) -> None:
        self.integral = 0.0

    def step(self, inp: ControlInput, dt: float) -> float:
        p = self.p
        e = inp.ref_rad - inp.theta_rad
        de = inp.ref_rate - inp.omega_rad_s
        unclamped = p.kp * e + p.ki * (self.integral + e * dt) + p.kd * de
        lim = p.tau_limit_nm
        if -lim < unclamped < lim or (unclamped >= lim and e < 0.0) or (unclamped <= -lim and e > 0.0):
            self.integral += e * dt
        tau = p.kp * e + p.ki * self.integral + p.kd * de
        return lim if tau > lim else -lim if tau < -lim else tau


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
