"""External-torque observers: the paper's AFOB and the NDO and RTOB baselines.

All estimate tau_d of ``J theta'' + C theta' + K theta = tau - tau_d`` on the nominal model, from
the torque the measured pressures imply and the encoder. They share one interface,
``reset()`` and ``step(sample, dt) -> tau_hat``, so each side can run all three on the same data
and feed any one of them to its controller.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Protocol

from .filters import KalmanVelocity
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

    m: float = param(0.1, 0, 10, lo_open=True, unit="s", doc="filter constant of eq. 11, paper Sec. IV-A")
    a: float = param(10.0, 0, 1e4, lo_open=True, unit="1/s", doc="forgetting rate of eqs. 15-18")
    kappa0: float = param(0.1, 0, 1e6, lo_open=True, unit="", doc="initial adaptive gain kappa(0)")
    eta: float = param(0.0, 0, 1e3, unit="", doc="weight of Gamma_2 in eq. 22 (paper uses 0)")
    delta: float = param(10.0, 0, 1e4, lo_open=True, unit="1/s", doc="adaptation gain of eq. 22 (the paper's lambda_i = 10)")


class Afob:
    """Adaptive force observer (eqs. 8-22), forward-Euler at the control period.

    kappa^-1 is integrated as ``(kappa^-1)' = -a kappa^-1 + sigma*^2`` (eq. 17 rewritten; eq. 18
    prints kappa0 where kappa0^-1 is meant).
    """

    def __init__(self, params: AfobParams = AfobParams(), nominal: NominalParams = NominalParams()) -> None:
        self.p = params
        self.mbar, self.cbar, self.kbar = nominal.j_kgm2, nominal.c_nms, nominal.k_nm
        self.reset()

    def reset(self, tau0_nm: float = 0.0) -> None:
        """Back to the initial state, the estimate starting at ``tau0_nm``."""
        self.sig_f = 0.0  # sigma*
        self.lam_f = 0.0  # Lambda*
        self.x2_f = 0.0  # x2*
        self.ups1 = 0.0
        self.ups2 = 0.0
        self.kinv = 1.0 / self.p.kappa0
        self.tau_hat = tau0_nm

    def step(self, sample: JointSample, dt: float) -> float:
        p = self.p
        x1, x2 = sample.theta_rad, sample.omega_rad_s
        sigma = -1.0 / self.mbar
        lam = (sample.tau_nm - self.cbar * x2 - self.kbar * x1) / self.mbar
        # Quantities at time k (explicit Euler uses them to move to k+1).
        sig_f, lam_f, x2_f = self.sig_f, self.lam_f, self.x2_f
        q = (x2 - x2_f) / p.m - lam_f  # ~ sigma* tau_d on the invariant manifold (eq. 12)
        gamma1 = self.ups1 * self.tau_hat - self.ups2
        gamma2 = sig_f * sig_f * self.tau_hat - sig_f * q
        kappa = 1.0 / self.kinv
        self.tau_hat += dt * (-p.delta * kappa * (gamma1 + p.eta * gamma2))
        self.ups1 += dt * (-p.a * self.ups1 + sig_f * sig_f)
        self.ups2 += dt * (-p.a * self.ups2 + sig_f * q)
        self.kinv += dt * (-p.a * self.kinv + sig_f * sig_f)
        self.sig_f += dt * (sigma - sig_f) / p.m
        self.lam_f += dt * (lam - lam_f) / p.m
        self.x2_f += dt * (x2 - x2_f) / p.m
        return self.tau_hat


@dataclasses.dataclass(frozen=True)
class NdoParams(Params):
    """Nonlinear disturbance observer (Chen), paper ref. [33]."""

    gain: float = param(10.0, 0, 1e4, lo_open=True, unit="1/s", doc="observer gain L_h = L_e, paper Sec. IV-A")


class Ndo:
    """Chen-style NDO: tau_hat' = L (tau_d - tau_hat), realised without acceleration.

    tau_hat = z - L M theta',  z' = L (tau - C theta' - K theta - tau_hat); forward Euler.
    """

    def __init__(self, params: NdoParams = NdoParams(), nominal: NominalParams = NominalParams()) -> None:
        self.p = params
        self.mbar, self.cbar, self.kbar = nominal.j_kgm2, nominal.c_nms, nominal.k_nm
        self.reset()

    def reset(self, tau0_nm: float = 0.0) -> None:
        """Back to the initial state, the estimate starting at ``tau0_nm``."""
        self.z: float | None = None
        self.tau_hat = self._tau0 = tau0_nm

    def step(self, sample: JointSample, dt: float) -> float:
        gain = self.p.gain
        om = sample.omega_rad_s
        if self.z is None:
            self.z = self._tau0 + gain * self.mbar * om  # start from tau_hat = tau0
        self.tau_hat = self.z - gain * self.mbar * om
        self.z += dt * gain * (sample.tau_nm - self.cbar * om - self.kbar * sample.theta_rad - self.tau_hat)
        return self.tau_hat


@dataclasses.dataclass(frozen=True)
class RtobParams(Params):
    """Reaction-torque observer with a Kalman velocity, paper ref. [35]."""

    cutoff_rad_s: float = param(350.0, 0, 1e5, lo_open=True, unit="rad/s", doc="observer cut-off beta, paper Sec. IV-A")
    sigma_a_rad_s2: float = param(1.0, 0, 1e5, lo_open=True, unit="rad/s^2", doc="Kalman process noise (white acceleration)")


class Rtob:
    """RTOB: tau_hat = LPF(tau - C w - K theta + g M w) - g M w, w from a Kalman filter.

    The low-pass g/(s+g) is discretised exactly, since g dt = 1.75 at the paper's rates.
    """

    def __init__(
        self,
        params: RtobParams = RtobParams(),
        nominal: NominalParams = NominalParams(),
        encoder_quantum_rad: float = 2 * math.pi / 4096,
    ) -> None:
        self.p = params
        self.mbar, self.cbar, self.kbar = nominal.j_kgm2, nominal.c_nms, nominal.k_nm
        self.kf = KalmanVelocity(params.sigma_a_rad_s2, encoder_quantum_rad)
        self._dt = -1.0
        self._alpha = 0.0
        self.reset()

    def reset(self, tau0_nm: float = 0.0) -> None:
        """Back to the initial state, the estimate starting at ``tau0_nm``."""
        self.kf.reset()
        self.lp: float | None = None
        self.tau_hat = self._tau0 = tau0_nm

    def step(self, sample: JointSample, dt: float) -> float:
        g = self.p.cutoff_rad_s
        if dt != self._dt:
            self._alpha = 1.0 - math.exp(-g * dt)
            self._dt = dt
        w = self.kf.step(sample.theta_rad, dt)
        gm = g * self.mbar * w
        u = sample.tau_nm - self.cbar * w - self.kbar * sample.theta_rad + gm
        if self.lp is None:
            self.lp = self._tau0 + gm  # start from tau_hat = tau0
        self.lp += self._alpha * (u - self.lp)
        self.tau_hat = self.lp - gm
        return self.tau_hat


OBSERVERS = ("afob", "ndo", "rtob")


@dataclasses.dataclass(frozen=True)
class ObserverParams(Params):
    """The three observers' parameters on one side."""

    afob: AfobParams = AfobParams()
    ndo: NdoParams = NdoParams()
    rtob: RtobParams = RtobParams()


class ObserverBank:
    """All three observers stepped on the same samples, so their estimates compare on equal data."""

    def __init__(self, params: ObserverParams, nominal: NominalParams, encoder_quantum_rad: float) -> None:
        self.afob = Afob(params.afob, nominal)
        self.ndo = Ndo(params.ndo, nominal)
        self.rtob = Rtob(params.rtob, nominal, encoder_quantum_rad)
        self.estimates = {"afob": 0.0, "ndo": 0.0, "rtob": 0.0}

    def reset(self, start: dict[str, float] | None = None) -> None:
        """Reset every observer, each estimate starting at ``start[name]`` (default 0)."""
        start = start or {}
        self.afob.reset(start.get("afob", 0.0))
        self.ndo.reset(start.get("ndo", 0.0))
        self.rtob.reset(start.get("rtob", 0.0))
        self.estimates = {n: start.get(n, 0.0) for n in OBSERVERS}

    def step(self, sample: JointSample, dt: float) -> dict[str, float]:
        """Step every observer; returns name -> tau_hat [N m] (the same dict, updated)."""
        est = self.estimates
        est["afob"] = self.afob.step(sample, dt)
        est["ndo"] = self.ndo.step(sample, dt)
        est["rtob"] = self.rtob.step(sample, dt)
        return est
