"""Real-time pacing: a monotonic clock with absolute deadlines, and the loop's timing statistics.

One :class:`LoopTimer` owns the pacing of a station: it sleeps to the next absolute deadline
(sleep, then a short spin for the last fraction of a millisecond, because ``time.sleep`` alone
overshoots by tens of microseconds; the spin is as long as this machine's wake-ups need, learnt
from the last few hundred, and never more than 5 % of the period), measures how late each tick
started and how long its work took, and counts deadline misses. A tick that overruns does not
cause a burst of catch-up ticks: the schedule skips to the next deadline in the future and the
skipped ticks count as misses.
"""

from __future__ import annotations

import collections
import os
import time

#: Seconds added to a station's clock: emulates another host's clock (stations on one machine share
#: CLOCK_MONOTONIC; two PCs never do). Tests set it; a user never needs to.
CLOCK_OFFSET_ENV = "TELEOP_EMULATE_CLOCK_OFFSET_S"


#: prctl(2) option: the slack the kernel may add to this thread's timer expiries.
PR_SET_TIMERSLACK = 29


def tighten_timer_slack(slack_ns: int = 1) -> bool:
    """Let the kernel wake the calling thread within ``slack_ns`` of its sleeps' ends (Linux; per
    thread). A normal thread's default slack is 50 µs, which the deadline spin otherwise burns CPU
    to cover. Returns whether it was applied (False off Linux: nothing changes)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return bool(libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(slack_ns), 0, 0, 0) == 0)
    except (OSError, AttributeError):
        return False


class MonotonicClock:
    """The real clock: ``time.monotonic`` seconds, sleeping to absolute deadlines."""

    #: The spin's bounds [s] when it is learnt (``spin_s=None``): at most what it always was.
    SPIN_MAX_S = 2e-4
    SPIN_MIN_S = 2e-5
    #: Added to the learnt overshoot: the spin covers the 99th percentile and this much more.
    SPIN_MARGIN_S = 2e-5
    #: The most of each period a learnt spin may take (:meth:`pace`): a spin burns a core while it
    #: lasts, so at 1 kHz a 0.2 ms spin is a fifth of a core for a few microseconds of punctuality.
    SPIN_SHARE = 0.05

    def __init__(self, spin_s: float | None = None, offset_s: float | None = None) -> None:
        # None: learn the spin from this machine's own wake-ups (the 99th percentile of how late the
        # last 256 sleeps woke, plus a margin, within the bounds); a number: spin exactly that
        self.spin_s = self.SPIN_MAX_S if spin_s is None else spin_s
        self.learning = spin_s is None
        self.spin_cap_s = self.SPIN_MAX_S  # a learnt spin's ceiling (:meth:`pace`)
        self.overshoot_s: collections.deque[float] = collections.deque(maxlen=256)
        self._sleeps = 0
        # another host's clock, emulated: TELEOP_EMULATE_CLOCK_OFFSET_S seconds added to every reading
        # (stations on one machine share CLOCK_MONOTONIC; two PCs never do)
        self.offset_s = float(os.environ.get(CLOCK_OFFSET_ENV, "0") or 0) if offset_s is None else offset_s

    def now(self) -> float:
        return time.monotonic() + self.offset_s

    def sleep_until(self, t_s: float) -> None:
        t_s -= self.offset_s
        remaining = t_s - time.monotonic()
        if remaining > self.spin_s:
            wake = t_s - self.spin_s
            time.sleep(remaining - self.spin_s)
            if self.learning:
                self._learn(time.monotonic() - wake)
        while time.monotonic() < t_s:
            time.sleep(0)  # yield the GIL to the network threads while spinning

    def pace(self, period_s: float) -> None:
        """Bound a learnt spin to :attr:`SPIN_SHARE` of ``period_s`` (the loop's period; a spin
        given explicitly is kept as given)."""
        self.spin_cap_s = min(self.SPIN_MAX_S, self.SPIN_SHARE * period_s)
        if self.learning:
            self.spin_s = min(self.spin_s, self.spin_cap_s)

    def _learn(self, overshoot_s: float) -> None:
        self.overshoot_s.append(overshoot_s)
        self._sleeps += 1
        if self._sleeps % 64 == 0 and len(self.overshoot_s) >= 128:
            late = sorted(self.overshoot_s)
            p99 = late[int(0.99 * (len(late) - 1))]
            self.spin_s = min(self.spin_cap_s, max(self.SPIN_MIN_S, p99 + self.SPIN_MARGIN_S))


class LoopStats:
    """Totals since start: ticks and deadline misses (a tick whose work ends after the next
    deadline). Per-tick lateness and compute time go out with the telemetry, where percentiles
    are computed off the loop thread."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.ticks = 0
        self.misses = 0

    def record(self, deadline: float, start: float, end: float) -> None:
        self.ticks += 1
        if end > deadline + self.period_s:
            self.misses += 1


class LoopTimer:
    """Absolute-deadline pacing for a fixed-rate loop.

    Usage::

        timer = LoopTimer(clock, period_s)
        while running:
            t = timer.wait()      # returns at the tick's deadline
            ...work...
            timer.done()
    """

    def __init__(self, clock: MonotonicClock, period_s: float) -> None:
        tighten_timer_slack()  # the thread that makes the timer is the one that waits on it
        if isinstance(clock, MonotonicClock):
            clock.pace(period_s)
        self.clock = clock
        self.period_s = period_s
        self.stats = LoopStats(period_s)
        self.deadline = clock.now() + period_s
        self._start = 0.0
        self.last_compute_s = 0.0

    def wait(self) -> float:
        """Sleep to the next deadline; returns the time the tick started."""
        self.clock.sleep_until(self.deadline)
        self._start = self.clock.now()
        return self._start

    def done(self) -> None:
        """Close the tick: record its timing and schedule the next deadline."""
        end = self.clock.now()
        self.last_compute_s = end - self._start
        self.stats.record(self.deadline, self._start, end)
        self.deadline += self.period_s
        if end > self.deadline:  # overran: skip to the next deadline still ahead
            skipped = int((end - self.deadline) / self.period_s) + 1
            self.stats.misses += skipped - 1 if skipped > 1 else 0
            self.deadline += skipped * self.period_s
