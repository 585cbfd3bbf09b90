"""Small discrete filters shared by the observers and the reference generators.

All are exact discretisations (zero-order hold on the input), so they stay correct when a
filter's pole is faster than the control rate (the 200 rad/s velocity low-pass at 5 ms is).
"""

from __future__ import annotations

import math

import numpy as np


class SecondOrderZOH:
    """y for ``m y'' + b y' + k y = g u``, discretised exactly with the input held per step.

    Used for the impedance filter (eq. 23) and the slave's reference state-variable filter. Gives
    y, y' and y'' (the latter from the dynamics at the step's end, with the held input).
    """

    __slots__ = ("m", "b", "k", "g", "y", "v", "acc", "_dt", "_ad", "_bd")

    def __init__(self, m: float, b: float, k: float, g: float = 1.0) -> None:
        self.m, self.b, self.k, self.g = m, b, k, g
        self._dt = -1.0
        self._ad = (1.0, 0.0, 0.0, 1.0)
        self._bd = (0.0, 0.0)
        self.reset()

    def reset(self, y: float = 0.0, v: float = 0.0) -> None:
        """Set the state to position ``y`` and rate ``v`` at rest input."""
        self.y, self.v = y, v
        self.acc = 0.0

    def prepare(self, dt: float) -> None:
        """Discretise for ``dt`` now (a real-time loop calls this before its first tick)."""
        if dt != self._dt:
            self._discretise(dt)

    def _discretise(self, dt: float) -> None:
        # scipy.linalg is imported here, when a filter is first discretised, not with the package: it
        # is a quarter of a second of every `teleop` command's start. The 2x2 system has a closed form,
        # but scipy's Pade expm is kept on purpose: every recording made so far replays bit for bit,
        # and the paper's figures stay bit-identical (tests/test_purity.py pins both choices).
        from scipy.linalg import expm

        a = np.array([[0.0, 1.0], [-self.k / self.m, -self.b / self.m]])
        bvec = np.array([0.0, self.g / self.m])
        aug = np.zeros((3, 3))
        aug[:2, :2] = a
        aug[:2, 2] = bvec
        e = expm(aug * dt)
        self._ad = (float(e[0, 0]), float(e[0, 1]), float(e[1, 0]), float(e[1, 1]))
        self._bd = (float(e[0, 2]), float(e[1, 2]))
        self._dt = dt

    def predict(self, u: float, dt: float) -> tuple[float, float, float, float]:
        """Where a step with input ``u`` held would end, and how an extra held input moves it:
        (y, v, dy/du, dv/du). A law that depends on the end of the step solves for it with these."""
        if dt != self._dt:
            self._discretise(dt)
        a00, a01, a10, a11 = self._ad
        b0, b1 = self._bd
        y, v = self.y, self.v
        return a00 * y + a01 * v + b0 * u, a10 * y + a11 * v + b1 * u, b0, b1

    def step(self, u: float, dt: float) -> float:
        """Advance by ``dt`` with input ``u`` held; returns y."""
        if dt != self._dt:
            self._discretise(dt)
        a00, a01, a10, a11 = self._ad
        b0, b1 = self._bd
        y, v = self.y, self.v
        self.y = a00 * y + a01 * v + b0 * u
        self.v = a10 * y + a11 * v + b1 * u
        self.acc = (self.g * u - self.b * self.v - self.k * self.y) / self.m
        return self.y


class ImpedanceFilter:
    """The master's impedance filter, paper eq. 23 in joint space, with a consistent sign.

    ``theta_mf = theta_d + x`` with ``J_d x'' + B_d x' + K_d x = -tau_hat_md - tau_hat_sd``: the
    input is the operator's applied torque (-tau_hat_md; an operator pushing +theta gives
    tau_hat_md < 0 in the load convention) minus the environment's reaction (tau_hat_sd > 0 when a
    wall resists +theta). Pushing moves the master's reference forward; the wall's reaction holds
    it back. (The sign as printed in the paper makes the master run away from the operator.)
    Discretised exactly (zero-order hold).
    """

    __slots__ = ("_f",)

    def __init__(self, j_d: float, b_d: float, k_d: float) -> None:
        self._f = SecondOrderZOH(j_d, b_d, k_d)

    @property
    def y(self) -> float:
        """Offset x added to theta_d [rad]."""
        return self._f.y

    @property
    def v(self) -> float:
        """Its rate [rad/s]."""
        return self._f.v

    @property
    def acc(self) -> float:
        """Its acceleration [rad/s^2]."""
        return self._f.acc

    def reset(self, y: float = 0.0, v: float = 0.0) -> None:
        """Start from offset ``y`` moving at ``v``."""
        self._f.reset(y, v)

    def prepare(self, dt: float) -> None:
        """Discretise for ``dt`` before the first real-time tick."""
        self._f.prepare(dt)

    def step(self, tau_hat_md_nm: float, tau_hat_sd_nm: float, dt: float) -> None:
        """Advance one period with the two estimates (load convention, as the observers give them)."""
        self._f.step(-tau_hat_md_nm - tau_hat_sd_nm, dt)

    def predict(self, tau_hat_md_nm: float, dt: float) -> tuple[float, float, float, float]:
        """The step's end with the operator's estimate alone, and how a reflected torque moves it:
        (y, v, dy/dtau, dv/dtau), the reflected torque entering with a minus sign."""
        y, v, b0, b1 = self._f.predict(-tau_hat_md_nm, dt)
        return y, v, -b0, -b1


class ReferenceFilter:
    """The slave's reference from the received master angle.

    The position reference is the received theta_m itself: filtering it would add the filter's
    lag (2/omega = 50 ms at 40 rad/s) to the tracking error. Its rate and acceleration come from a
    critically damped state-variable filter at ``omega_rad_s`` driven by theta_m, or the rate is
    the master's sent omega_m (``velocity="received"``, an option to compare).
    """

    __slots__ = ("_svf", "_received")

    def __init__(self, omega_rad_s: float, velocity: str = "filter") -> None:
        w = omega_rad_s
        self._svf = SecondOrderZOH(1.0, 2.0 * w, w * w, w * w)
        self._received = velocity == "received"

    def reset(self, theta_rad: float) -> None:
        """At rest at ``theta_rad``."""
        self._svf.reset(theta_rad)

    def prepare(self, dt: float) -> None:
        """Discretise for ``dt`` before the first real-time tick."""
        self._svf.prepare(dt)

    def step(self, theta_m_rad: float, omega_m_rad_s: float, dt: float) -> tuple[float, float, float]:
        """(position, rate, acceleration) of the reference for this tick."""
        f = self._svf
        f.step(theta_m_rad, dt)
        return theta_m_rad, omega_m_rad_s if self._received else f.v, f.acc


class VelocityEstimator:
    """Backward difference of the encoder angle through a first-order low-pass (exact ZOH)."""

    __slots__ = ("wc", "omega", "_last", "_dt", "_a")

    def __init__(self, cutoff_rad_s: float = 200.0) -> None:
        self.wc = cutoff_rad_s
        self._dt = -1.0
        self._a = 0.0
        self.reset()

    def reset(self) -> None:
        """Forget the history (the next call only primes the difference)."""
        self._last: float | None = None
        self.omega = 0.0

    def step(self, theta_rad: float, dt: float) -> float:
        """Angular rate estimate [rad/s] after a new angle sample."""
        if dt != self._dt:
            self._a = 1.0 - math.exp(-self.wc * dt)
            self._dt = dt
        if self._last is not None:
            raw = (theta_rad - self._last) / dt
            self.omega += self._a * (raw - self.omega)
        self._last = theta_rad
        return self.omega


class KalmanVelocity:
    """Constant-velocity Kalman filter on the encoder angle (used by the RTOB, paper ref. [35]).

    Process noise is white acceleration of standard deviation ``sigma_a``; measurement noise is
    the encoder's uniform quantisation error, variance q^2/12.
    """

    __slots__ = ("sigma_a", "r", "theta", "omega", "p00", "p01", "p11", "_primed")

    def __init__(self, sigma_a_rad_s2: float = 1.0, quantum_rad: float = 2 * math.pi / 4096) -> None:
        self.sigma_a = sigma_a_rad_s2
        self.r = max(quantum_rad**2 / 12.0, 1e-14)
        self.reset()

    def reset(self) -> None:
        """Forget the state."""
        self.theta = 0.0
        self.omega = 0.0
        self.p00, self.p01, self.p11 = self.r, 0.0, 1.0
        self._primed = False

    def step(self, theta_rad: float, dt: float) -> float:
        """Filtered rate [rad/s] after a new angle sample."""
        if not self._primed:
            self.theta = theta_rad
            self._primed = True
            return self.omega
        # predict
        th = self.theta + dt * self.omega
        q = self.sigma_a**2
        dt2 = dt * dt
        p00 = self.p00 + dt * (2.0 * self.p01 + dt * self.p11) + q * dt2 * dt2 / 4.0
        p01 = self.p01 + dt * self.p11 + q * dt2 * dt / 2.0
        p11 = self.p11 + q * dt2
        # update
        s = p00 + self.r
        k0, k1 = p00 / s, p01 / s
        innov = theta_rad - th
        self.theta = th + k0 * innov
        self.omega += k1 * innov
        self.p00 = (1.0 - k0) * p00
        self.p01 = (1.0 - k0) * p01
        self.p11 = p11 - k1 * p01
        return self.omega
