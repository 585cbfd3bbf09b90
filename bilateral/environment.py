"""What the simulated arms touch: the wall on the slave and the operator's hand on the master.

Both are loads in the paper's load convention: they return tau_d, the external torque that enters
the joint dynamics as ``... = tau - tau_d``. An operator pushing the master in +theta gives
tau_md < 0; a wall resisting the slave's +theta motion gives tau_sd > 0.

A load is evaluated inside the plant's integrator (at every Runge-Kutta stage), because a stiff
wall changes faster than the control period.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import Protocol

from .kernels import jitable
from .params import ConfigError, Params, param
from .trajectories import min_jerk

DEG = math.pi / 180.0


class Load(Protocol):
    """An external torque that depends on the joint state."""

    def torque(self, t_s: float, theta_rad: float, omega_rad_s: float) -> float:
        """tau_d [N m] in the load convention at time ``t_s`` and joint state."""
        ...

    def stiffness(self) -> float:
        """Largest d(tau)/d(theta) the load can present [N m/rad] (sizes the integrator step)."""
        ...

    def damping(self) -> float:
        """Largest d(tau)/d(omega) [N m s/rad] (sizes the integrator step)."""
        ...

    # A load that switches branch (a unilateral contact) may also define
    # ``switch(theta, omega) -> float``, continuous and > 0 exactly on the active branch; the
    # plant then locates the switching instant instead of stepping across the kink.


@dataclasses.dataclass(frozen=True)
class WallParams(Params):
    """Unilateral spring-damper wall: tau_sd = max(0, Ke pen + Be pen'), pen = theta - theta_w > 0."""

    theta_w_deg: float = param(
        5.0, -90, 90, unit="deg", doc="wall position: the slave meets it at about 12-13 s of a contact run"
    )
    ke_nm_rad: float = param(5.0, 0, 1e6, unit="N m/rad", doc="wall stiffness (soft preset)")
    be_nms_rad: float = param(0.04, 0, 1e4, unit="N m s/rad", doc="wall damping (soft preset)")


#: The wall presets. The paper's spring and damper values read per metre at a 0.1 m lever give the
#: joint-space `soft` and `stiff`; the `-literal` presets take its N/mm figures at face value.
WALL_PRESETS: dict[str, WallParams] = {
    "soft": WallParams(ke_nm_rad=5.0, be_nms_rad=0.04),
    "stiff": WallParams(ke_nm_rad=28.0, be_nms_rad=0.2),
    "soft-literal": WallParams(ke_nm_rad=5000.0, be_nms_rad=40.0),
    "stiff-literal": WallParams(ke_nm_rad=28000.0, be_nms_rad=200.0),
}


def wall_preset(name: str) -> WallParams:
    """The named wall preset.

    Raises:
        ConfigError: Unknown preset name.
    """
    try:
        return WALL_PRESETS[name]
    except KeyError:
        raise ConfigError("wall", f"{name!r} is not one of: {', '.join(WALL_PRESETS)}") from None


class Wall:
    """The unilateral wall as a :class:`Load`."""

    __slots__ = ("theta_w", "ke", "be")

    def __init__(self, params: WallParams) -> None:
        self.theta_w = params.theta_w_deg * DEG
        self.ke = params.ke_nm_rad
        self.be = params.be_nms_rad

    def torque(self, t_s: float, theta_rad: float, omega_rad_s: float) -> float:
        pen = theta_rad - self.theta_w
        if pen <= 0.0:
            return 0.0
        f = self.ke * pen + self.be * omega_rad_s
        return f if f > 0.0 else 0.0

    def switch(self, theta_rad: float, omega_rad_s: float) -> float:
        """Continuous function that is > 0 exactly while the wall pushes.

        min(pen, pen + (Be/Ke) omega): positive iff pen > 0 and Ke pen + Be omega > 0. The
        integrator splits its substep where this changes sign.
        """
        pen = theta_rad - self.theta_w
        if self.ke <= 0.0:
            return pen if omega_rad_s > 0.0 else min(pen, 0.0)
        return min(pen, pen + self.be / self.ke * omega_rad_s)

    def in_contact(self, theta_rad: float) -> bool:
        """True while the arm penetrates the wall."""
        return theta_rad > self.theta_w

    def stiffness(self) -> float:
        return self.ke

    def damping(self) -> float:
        return self.be


class NoLoad:
    """Free space."""

    def torque(self, t_s: float, theta_rad: float, omega_rad_s: float) -> float:
        return 0.0

    def stiffness(self) -> float:
        return 0.0

    def damping(self) -> float:
        return 0.0


@dataclasses.dataclass(frozen=True)
class OperatorParams(Params):
    """The operator's hand: a spring-damper pulling the master toward an intended angle."""

    k_h_nm_rad: float = param(10.0, 0, 1e3, unit="N m/rad", doc="hand stiffness: a relaxed grip on a 0.1 m handle")
    b_h_nms_rad: float = param(0.2, 0, 1e2, unit="N m s/rad", doc="hand damping: keeps the hand-arm pair well damped")


#: An intent profile: time -> (intended angle [rad], its rate [rad/s]).
Intent = Callable[[float], "tuple[float, float]"]


@dataclasses.dataclass(frozen=True)
class PushIntent(Params):
    """0 -> peak -> 0 with minimum-jerk ramps: the contact-and-recovery intent."""

    peak_deg: float = param(16.0, -90, 90, unit="deg", doc="intended push angle: 11 deg past the wall, a firm push")
    up_s: float = param(10.2, 0, unit="s", doc="ramp-up start; contact with the 5 deg wall near 12 s")
    down_s: float = param(16.5, 0, unit="s", doc="ramp-down start; leaves the wall near 18 s")
    ramp_s: float = param(3.0, 0, 60, lo_open=True, unit="s", doc="ramp duration: a human-paced push and release")

    def check(self) -> None:
        if self.down_s < self.up_s + self.ramp_s:
            raise ConfigError(
                "down_s",
                f"{self.down_s!r} starts before the ramp up ends "
                f"(needs >= up_s + ramp_s = {self.up_s + self.ramp_s:g})",
            )

    def __call__(self, t_s: float) -> tuple[float, float]:
        return push_intent(self.consts, t_s)

    @functools.cached_property
    def consts(self) -> tuple[float, float, float, float]:
        """:func:`push_intent`'s constants: the peak [rad], up, down, ramp [s]."""
        return float(self.peak_deg * DEG), float(self.up_s), float(self.down_s), float(self.ramp_s)


@jitable
def push_intent(c: tuple[float, float, float, float], t_s: float) -> tuple[float, float]:
    """:class:`PushIntent` at ``t_s``: the intended angle and its rate."""
    peak, up, down, ramp = c[0], c[1], c[2], c[3]
    if t_s < down:
        s, ds = min_jerk((t_s - up) / ramp)
        return peak * s, peak * ds / ramp
    s, ds = min_jerk((t_s - down) / ramp)
    return peak * (1.0 - s), -peak * ds / ramp


class HeldIntent:
    """A settable intended angle (manual mode), approached with a first-order slew so a slider
    moved in one jump does not make the hand's spring jump."""

    __slots__ = ("target_rad", "value_rad", "tau_s", "_t_last")

    def __init__(self, target_rad: float = 0.0, tau_s: float = 0.2) -> None:
        self.target_rad = target_rad
        self.value_rad = target_rad
        self.tau_s = tau_s
        self._t_last: float | None = None

    def __call__(self, t_s: float) -> tuple[float, float]:
        if self._t_last is not None and t_s > self._t_last:
            a = 1.0 - math.exp(-(t_s - self._t_last) / self.tau_s)
            self.value_rad += a * (self.target_rad - self.value_rad)
        self._t_last = t_s
        return self.value_rad, (self.target_rad - self.value_rad) / self.tau_s


class Operator:
    """The hand as a :class:`Load` on the master: tau_md = -(K_h (th_i - th) + B_h (th_i' - th'))."""

    __slots__ = ("k_h", "b_h", "intent", "intent_rad")

    def __init__(self, params: OperatorParams, intent: Intent) -> None:
        self.k_h = params.k_h_nm_rad
        self.b_h = params.b_h_nms_rad
        self.intent = intent
        self.intent_rad = 0.0  # the angle the hand wanted at the last evaluation (for records)

    def torque(self, t_s: float, theta_rad: float, omega_rad_s: float) -> float:
        th_i, om_i = self.intent(t_s)
        self.intent_rad = th_i
        return -(self.k_h * (th_i - theta_rad) + self.b_h * (om_i - omega_rad_s))

    def stiffness(self) -> float:
        return self.k_h

    def damping(self) -> float:
        return self.b_h
