"""Small discrete filters shared by the observers and the reference generators.

All are exact discretisations (zero-order hold on the input), so they stay correct when a
filter's pole is faster than the control rate (the 200 rad/s velocity low-pass at 5 ms is).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm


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
        a = np.array([[0.0, 1.0], [-self.k / self.m, -self.b / self.m]])
        bvec = np.array([0.0, self.g / self.m])
        aug = np.zeros((3, 3))
        aug[:2, :2] = a
        aug[:2, 2] = bvec
        e = expm(aug * dt)
        self._ad = (float(e[0, 0]), float(e[0, 1]), float(e[1, 0]), float(e[1, 1]))
        self._bd = (float(e[0, 2]), float(e[1, 2]))
        self._dt = dt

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
