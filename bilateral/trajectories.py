"""Smooth paths: the minimum-jerk blend and the glide that replaces any jump of a reference.

A station never lets a reference jump: a scenario change, a resumed link or a law hand-over fades
the difference out along a minimum-jerk path instead.
"""

from __future__ import annotations

from .kernels import State, jitable, state_field


@jitable
def min_jerk(x: float) -> tuple[float, float]:
    """Minimum-jerk blend s(x) = 10x^3 - 15x^4 + 6x^5 on [0, 1] and ds/dx, clamped outside."""
    if x <= 0.0:
        return 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0
    x2 = x * x
    y = 1.0 - x  # (squared by multiplying: CPython's y ** 2 is libm's pow, 1 ulp off y * y in 0.1 % of
    # cases, and a compiled kernel multiplies: the product is the same everywhere)
    return x2 * x * (10.0 - 15.0 * x + 6.0 * x2), 30.0 * x2 * (y * y)


# a glide's state: its speed, the offset, when it started, how long it takes
GRATE, GOFFSET, GT0, GDUR = range(4)


@jitable
def glide_start(s: State, offset: float, now_s: float) -> None:
    """:meth:`Glide.start` on the glide's state."""
    s[GOFFSET], s[GT0], s[GDUR] = offset, now_s, abs(offset) / s[GRATE]


@jitable
def glide_value(s: State, now_s: float) -> tuple[float, float]:
    """:meth:`Glide.value` on the glide's state."""
    offset = s[GOFFSET]
    if offset == 0.0:
        return 0.0, 0.0
    dur = s[GDUR]
    if dur <= 0.0 or now_s >= s[GT0] + dur:
        s[GOFFSET] = 0.0
        return 0.0, 0.0
    x, dx = min_jerk((now_s - s[GT0]) / dur)
    return offset * (1.0 - x), -offset * dx / dur


class Glide:
    """An offset that fades to zero along a minimum-jerk path at a bounded speed.

    Used wherever a reference would otherwise jump: the slave re-joining the live master angle
    after a link loss, and the master changing task (scenario start or stop). The arithmetic is
    :func:`glide_value` on the state ``s`` (``G*`` indices).
    """

    __slots__ = ("s",)

    def __init__(self, rate_rad_s: float) -> None:
        self.s = [float(rate_rad_s), 0.0, 0.0, 0.0]

    rate = state_field(GRATE)
    offset = state_field(GOFFSET)
    t0 = state_field(GT0)
    dur = state_field(GDUR)

    def start(self, offset: float, now_s: float) -> None:
        """Begin fading ``offset`` out from ``now_s``."""
        glide_start(self.s, offset, now_s)

    def value(self, now_s: float) -> tuple[float, float]:
        """Current offset and its rate."""
        return glide_value(self.s, now_s)
