"""Smooth paths: the minimum-jerk blend and the glide that replaces any jump of a reference.

A station never lets a reference jump: a scenario change, a resumed link or a law hand-over fades
the difference out along a minimum-jerk path instead.
"""

from __future__ import annotations


def min_jerk(x: float) -> tuple[float, float]:
    """Minimum-jerk blend s(x) = 10x^3 - 15x^4 + 6x^5 on [0, 1] and ds/dx, clamped outside."""
    if x <= 0.0:
        return 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0
    x2 = x * x
    return x2 * x * (10.0 - 15.0 * x + 6.0 * x2), 30.0 * x2 * (1.0 - x) ** 2


class Glide:
    """An offset that fades to zero along a minimum-jerk path at a bounded speed.

    Used wherever a reference would otherwise jump: the slave re-joining the live master angle
    after a link loss, and the master changing task (scenario start or stop).
    """

    __slots__ = ("rate", "offset", "t0", "dur")

    def __init__(self, rate_rad_s: float) -> None:
        self.rate = rate_rad_s
        self.offset = 0.0
        self.t0 = 0.0
        self.dur = 0.0

    def start(self, offset: float, now_s: float) -> None:
        """Begin fading ``offset`` out from ``now_s``."""
        self.offset, self.t0, self.dur = offset, now_s, abs(offset) / self.rate

    def value(self, now_s: float) -> tuple[float, float]:
        """Current offset and its rate."""
        if self.offset == 0.0:
            return 0.0, 0.0
        if self.dur <= 0.0 or now_s >= self.t0 + self.dur:
            self.offset = 0.0
            return 0.0, 0.0
        s, ds = min_jerk((now_s - self.t0) / self.dur)
        return self.offset * (1.0 - s), -self.offset * ds / self.dur
