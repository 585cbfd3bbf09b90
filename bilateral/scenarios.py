"""The paper's experiments as scenarios: what the master is asked to do and what the slave meets.

* ``free-space``: the master tracks a decaying linear chirp theta_d, nothing touches either arm,
  the impedance filter is off (paper Sec. IV-B, Fig. 5, Table 3).
* ``contact-soft`` / ``contact-stiff`` (and ``-literal`` variants): theta_d = 0, the operator model
  pushes the master 0 -> 16 deg -> 0, the slave meets the wall at 5 deg and leaves it again; the
  impedance filter reflects the estimated contact torque (paper Sec. IV-C, Figs. 6-9).
* ``free-space-held``: the operator's hand holds the master and moves it along the same chirp,
  the impedance filter on: the reflected force is in the operator's loop, so a coupling's price in
  free space (a wave's damper, a passivity controller) shows in what the master does.
* ``manual``: theta_d = 0, impedance on, the operator's intent is set live (dashboard hand).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable

from .environment import DEG, WALL_PRESETS, HeldIntent, Intent, PushIntent, WallParams, wall_preset
from .kernels import jitable
from .params import ConfigError, Params, param

#: A master reference: scenario time -> (theta_d, theta_d', theta_d'') in rad, rad/s, rad/s^2.
Reference = Callable[[float], "tuple[float, float, float]"]


@dataclasses.dataclass(frozen=True)
class ChirpParams(Params):
    """theta_d = A(t) sin phi(t), A = A0 (1 - decay t), frequency swept linearly (docs/design.md, scenarios)."""

    amp_deg: float = param(4 * math.pi, 0, 90, unit="deg", doc="4 pi deg, paper Sec. IV-B")
    decay_per_s: float = param(0.03, 0, 1, unit="1/s", doc="amplitude shrinks as (1 - 0.03 t), paper Sec. IV-B")
    f_start_hz: float = param(0.36, 0, 100, unit="Hz", doc="chirp start frequency, paper Sec. IV-B")
    f_end_hz: float = param(0.72, 0, 100, unit="Hz", doc="end frequency of the sweep: 0.36 -> 0.72 Hz over 30 s")
    sweep_s: float = param(30.0, 0, 1e4, lo_open=True, unit="s", doc="sweep length = run length")

    def __call__(self, t_s: float) -> tuple[float, float, float]:
        return chirp(self.consts, t_s)

    @functools.cached_property
    def consts(self) -> tuple[float, float, float, float, float]:
        """:func:`chirp`'s constants: the amplitude [deg], decay, start and end frequencies, sweep."""
        c = (self.amp_deg, self.decay_per_s, self.f_start_hz, self.f_end_hz, self.sweep_s)
        return float(c[0]), float(c[1]), float(c[2]), float(c[3]), float(c[4])


@jitable
def chirp(c: tuple[float, float, float, float, float], t_s: float) -> tuple[float, float, float]:
    """:class:`ChirpParams` at ``t_s``: theta_d and its two derivatives."""
    amp_deg, decay, f_start, f_end, sweep = c[0], c[1], c[2], c[3], c[4]
    a0 = amp_deg * DEG
    amp, damp = a0 * (1.0 - decay * t_s), -a0 * decay
    k = (f_end - f_start) / sweep
    two_pi = 2.0 * math.pi
    phi = two_pi * (f_start * t_s + 0.5 * k * t_s * t_s)
    dphi = two_pi * (f_start + k * t_s)
    ddphi = two_pi * k
    sp, cp = math.sin(phi), math.cos(phi)
    th = amp * sp
    dth = damp * sp + amp * cp * dphi
    ddth = 2.0 * damp * cp * dphi + amp * (cp * ddphi - sp * dphi * dphi)
    return th, dth, ddth


def zero_reference(t_s: float) -> tuple[float, float, float]:
    """theta_d = 0 (home position), paper Sec. IV-C."""
    return 0.0, 0.0, 0.0


SCENARIOS = (
    "free-space",
    "free-space-held",
    "contact-soft",
    "contact-stiff",
    "contact-soft-literal",
    "contact-stiff-literal",
    "manual",
)


class ChirpIntent:
    """The operator's hand following the free-space chirp (``free-space-held``)."""

    def __init__(self, chirp: ChirpParams) -> None:
        self.chirp = chirp

    def __call__(self, t_s: float) -> tuple[float, float]:
        th, dth, _ = self.chirp(t_s)
        return th, dth


@dataclasses.dataclass(frozen=True)
class ScenarioParams(Params):
    """Scenario timing; every scenario reads the part it needs."""

    chirp: ChirpParams = ChirpParams()
    push_soft: PushIntent = PushIntent(up_s=10.2, down_s=16.5)
    push_stiff: PushIntent = PushIntent(up_s=11.2, down_s=17.5)
    free_duration_s: float = param(30.0, 0, 1e5, lo_open=True, unit="s", doc="free-space run length, paper Fig. 5")
    contact_duration_s: float = param(
        25.0, 0, 1e5, lo_open=True, unit="s", doc="contact run length: rest, push, hold, release, rest"
    )
    hold_s: float = param(
        0.0,
        0,
        1e4,
        unit="s",
        doc="contact: the operator holds the push this long before the ramp-down, the run "
        "lengthening to fit; 0 = the push's own timing (a hold of 3-4 s)",
    )

    def push(self, stiff: bool) -> PushIntent:
        """The contact push, with ``hold_s`` applied."""
        push = self.push_stiff if stiff else self.push_soft
        if self.hold_s > 0.0:
            push = dataclasses.replace(push, down_s=push.up_s + push.ramp_s + self.hold_s)
        return push

    def contact_length_s(self, stiff: bool) -> float:
        """The contact run's length: as configured, or longer by what the hold added."""
        base = self.push_stiff if stiff else self.push_soft
        return self.contact_duration_s + max(0.0, self.push(stiff).down_s - base.down_s)


@dataclasses.dataclass
class Scenario:
    """A resolved scenario.

    Attributes:
        name: Scenario name.
        duration_s: Default run length.
        reference: The master's theta_d.
        impedance: Whether the impedance filter reflects force (off in free space).
        intent: The operator's intent on the master, or None (no hand on the stick).
        wall: The wall on the slave, or None (free space).
    """

    name: str
    duration_s: float
    reference: Reference
    impedance: bool
    intent: Intent | None
    wall: WallParams | None


def make_scenario(name: str, params: ScenarioParams = ScenarioParams(), wall: WallParams | None = None) -> Scenario:
    """Resolve a scenario by name.

    Args:
        name: One of :data:`SCENARIOS`.
        params: Timing parameters.
        wall: Overrides the scenario's wall preset (contact and manual scenarios).

    Raises:
        ConfigError: Unknown scenario.
    """
    if name == "free-space":
        return Scenario(name, params.free_duration_s, params.chirp, False, None, None)
    if name == "free-space-held":
        return Scenario(name, params.free_duration_s, zero_reference, True, ChirpIntent(params.chirp), None)
    if name.startswith("contact-"):
        preset = name.removeprefix("contact-")
        stiff = preset.startswith("stiff")
        push = params.push(stiff)
        known = WALL_PRESETS
        chosen = wall if wall is not None else wall_preset(preset) if preset in known else None
        if chosen is None:
            raise ConfigError("scenario", f"{name!r} is not one of: {', '.join(SCENARIOS)}")
        return Scenario(name, params.contact_length_s(stiff), zero_reference, True, push, chosen)
    if name == "manual":
        held_wall = wall if wall is not None else wall_preset("soft")
        return Scenario(name, math.inf, zero_reference, True, HeldIntent(), held_wall)
    raise ConfigError("scenario", f"{name!r} is not one of: {', '.join(SCENARIOS)}")
