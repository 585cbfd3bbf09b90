"""Small discrete filters shared by the observers and the reference generators.

All are exact discretisations (zero-order hold on the input), so they stay correct when a
filter's pole is faster than the control rate (the 200 rad/s velocity low-pass at 5 ms is).

Each filter's arithmetic is a kernel (:func:`bilateral.kernels.jitable`): a function of the filter's
constants (a tuple of floats) and its state (a sequence of floats it updates in place: a list here,
a float64 array in a compiled tick). The classes hold the two and call it; the compiled tick calls
the same functions on the same numbers.
"""

from __future__ import annotations

import math

from .kernels import State, jitable, state_field

# SecondOrderZOH's state: y, y', y'', the period it is discretised for, and its discretisation.
ZY, ZV, ZACC, ZDT, ZA00, ZA01, ZA10, ZA11, ZB0, ZB1 = range(10)
# its constants: m, b, k, g
ZM, ZB, ZK, ZG = range(4)


@jitable
def zoh_step(c: tuple[float, ...], s: State, u: float) -> float:
    """:meth:`SecondOrderZOH.step` with the discretisation in ``s``; returns y."""
    y, v = s[ZY], s[ZV]
    s[ZY] = s[ZA00] * y + s[ZA01] * v + s[ZB0] * u
    s[ZV] = s[ZA10] * y + s[ZA11] * v + s[ZB1] * u
    s[ZACC] = (c[ZG] * u - c[ZB] * s[ZV] - c[ZK] * s[ZY]) / c[ZM]
    return s[ZY]


@jitable
def zoh_predict(s: State, u: float) -> tuple[float, float, float, float]:
    """:meth:`SecondOrderZOH.predict` with the discretisation in ``s``."""
    y, v = s[ZY], s[ZV]
    return s[ZA00] * y + s[ZA01] * v + s[ZB0] * u, s[ZA10] * y + s[ZA11] * v + s[ZB1] * u, s[ZB0], s[ZB1]


class SecondOrderZOH:
    """y for ``m y'' + b y' + k y = g u``, discretised exactly with the input held per step.

    Used for the impedance filter (eq. 23) and the slave's reference state-variable filter. Gives
    y, y' and y'' (the latter from the dynamics at the step's end, with the held input). The
    arithmetic is :func:`zoh_step`; ``c`` its constants, ``s`` its state (``Z*`` indices).
    """

    __slots__ = ("c", "s")

    def __init__(self, m: float, b: float, k: float, g: float = 1.0) -> None:
        self.c = (float(m), float(b), float(k), float(g))
        self.s = [0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]

    y = state_field(ZY)

    v = state_field(ZV)

    acc = state_field(ZACC)

    def reset(self, y: float = 0.0, v: float = 0.0) -> None:
        """Set the state to position ``y`` and rate ``v`` at rest input."""
        s = self.s
        s[ZY], s[ZV], s[ZACC] = y, v, 0.0

    def prepare(self, dt: float) -> None:
        """Discretise for ``dt`` now (a real-time loop calls this before its first tick)."""
        if dt != self.s[ZDT]:
            self._discretise(dt)

    def _discretise(self, dt: float) -> None:
        # scipy.linalg is imported here, when a filter is first discretised, not with the package: it
        # is a quarter of a second of every `teleop` command's start. The 2x2 system has a closed form,
        # but scipy's Pade expm is kept on purpose: every recording made so far replays bit for bit,
        # and the paper's figures stay bit-identical (tests/test_purity.py pins both choices). numpy
        # too loads here, not when the package's names are read (`teleop`'s parser lists the observers).
        import numpy as np
        from scipy.linalg import expm

        m, b, k, g = self.c
        a = np.array([[0.0, 1.0], [-k / m, -b / m]])
        bvec = np.array([0.0, g / m])
        aug = np.zeros((3, 3))
        aug[:2, :2] = a
        aug[:2, 2] = bvec
        e = expm(aug * dt)
        s = self.s
        s[ZA00], s[ZA01], s[ZA10], s[ZA11] = float(e[0, 0]), float(e[0, 1]), float(e[1, 0]), float(e[1, 1])
        s[ZB0], s[ZB1] = float(e[0, 2]), float(e[1, 2])
        s[ZDT] = dt

    def predict(self, u: float, dt: float) -> tuple[float, float, float, float]:
        """Where a step with input ``u`` held would end, and how an extra held input moves it:
        (y, v, dy/du, dv/du). A law that depends on the end of the step solves for it with these."""
        if dt != self.s[ZDT]:
            self._discretise(dt)
        return zoh_predict(self.s, u)

    def step(self, u: float, dt: float) -> float:
        """Advance by ``dt`` with input ``u`` held; returns y."""
        if dt != self.s[ZDT]:
            self._discretise(dt)
        return zoh_step(self.c, self.s, u)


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
        return float(self._f.s[ZY])

    @property
    def v(self) -> float:
        """Its rate [rad/s]."""
        return float(self._f.s[ZV])

    @property
    def acc(self) -> float:
        """Its acceleration [rad/s^2]."""
        return float(self._f.s[ZACC])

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
        f.prepare(dt)
        return svf_step(f.c, f.s, self._received, theta_m_rad, omega_m_rad_s)


@jitable
def svf_step(
    c: tuple[float, ...], s: State, received: bool, theta_m: float, omega_m: float
) -> tuple[float, float, float]:
    """:meth:`ReferenceFilter.step` on its filter's constants and state (discretised)."""
    zoh_step(c, s, theta_m)
    return theta_m, omega_m if received else s[ZV], s[ZACC]


# VelocityEstimator's state: omega, the last angle, whether there is one, the period, its pole
VOMEGA, VLAST, VPRIMED, VDT, VA = range(5)


@jitable
def velocity_step(wc: float, s: State, theta: float, dt: float) -> float:
    """:meth:`VelocityEstimator.step`: the rate after a new angle."""
    if dt != s[VDT]:
        s[VA] = 1.0 - math.exp(-wc * dt)
        s[VDT] = dt
    if s[VPRIMED] != 0.0:
        raw = (theta - s[VLAST]) / dt
        s[VOMEGA] += s[VA] * (raw - s[VOMEGA])
    s[VLAST] = theta
    s[VPRIMED] = 1.0
    return s[VOMEGA]


class VelocityEstimator:
    """Backward difference of the encoder angle through a first-order low-pass (exact ZOH):
    :func:`velocity_step` on its state ``s`` (``V*`` indices)."""

    __slots__ = ("wc", "s")

    def __init__(self, cutoff_rad_s: float = 200.0) -> None:
        self.wc = float(cutoff_rad_s)
        self.s = [0.0, 0.0, 0.0, -1.0, 0.0]

    omega = state_field(VOMEGA)

    def reset(self) -> None:
        """Forget the history (the next call only primes the difference)."""
        s = self.s
        s[VOMEGA], s[VLAST], s[VPRIMED] = 0.0, 0.0, 0.0

    def step(self, theta_rad: float, dt: float) -> float:
        """Angular rate estimate [rad/s] after a new angle sample."""
        return velocity_step(self.wc, self.s, theta_rad, dt)


# KalmanVelocity's state: angle, rate, the covariance p00 p01 p11, whether primed
KTHETA, KOMEGA, KP00, KP01, KP11, KPRIMED = range(6)


@jitable
def kalman_reset(r: float, s: State) -> None:
    """:meth:`KalmanVelocity.reset` on its state."""
    s[KTHETA], s[KOMEGA], s[KP00], s[KP01], s[KP11], s[KPRIMED] = 0.0, 0.0, r, 0.0, 1.0, 0.0


@jitable
def kalman_step(sigma_a: float, r: float, s: State, theta_rad: float, dt: float) -> float:
    """:meth:`KalmanVelocity.step`: the filtered rate after a new angle."""
    if s[KPRIMED] == 0.0:
        s[KTHETA] = theta_rad
        s[KPRIMED] = 1.0
        return s[KOMEGA]
    # predict
    th = s[KTHETA] + dt * s[KOMEGA]
    q = sigma_a * sigma_a  # (multiplied, not pow: see bilateral.trajectories.min_jerk)
    dt2 = dt * dt
    p00 = s[KP00] + dt * (2.0 * s[KP01] + dt * s[KP11]) + q * dt2 * dt2 / 4.0
    p01 = s[KP01] + dt * s[KP11] + q * dt2 * dt / 2.0
    p11 = s[KP11] + q * dt2
    # update
    sv = p00 + r
    k0, k1 = p00 / sv, p01 / sv
    innov = theta_rad - th
    s[KTHETA] = th + k0 * innov
    s[KOMEGA] += k1 * innov
    s[KP00] = (1.0 - k0) * p00
    s[KP01] = (1.0 - k0) * p01
    s[KP11] = p11 - k1 * p01
    return s[KOMEGA]


class KalmanVelocity:
    """Constant-velocity Kalman filter on the encoder angle (used by the RTOB, paper ref. [35]).

    Process noise is white acceleration of standard deviation ``sigma_a``; measurement noise is
    the encoder's uniform quantisation error, variance q^2/12. :func:`kalman_step` on ``s``.
    """

    __slots__ = ("sigma_a", "r", "s")

    def __init__(self, sigma_a_rad_s2: float = 1.0, quantum_rad: float = 2 * math.pi / 4096) -> None:
        self.sigma_a = float(sigma_a_rad_s2)
        self.r = max(quantum_rad**2 / 12.0, 1e-14)
        self.s = [0.0] * 6
        self.reset()

    omega = state_field(KOMEGA)

    def reset(self) -> None:
        """Forget the state."""
        kalman_reset(self.r, self.s)

    def step(self, theta_rad: float, dt: float) -> float:
        """Filtered rate [rad/s] after a new angle sample."""
        return kalman_step(self.sigma_a, self.r, self.s, theta_rad, dt)
