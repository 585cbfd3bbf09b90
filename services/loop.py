"""Real-time pacing: a monotonic clock with absolute deadlines, and the loop's timing statistics.

One :class:`LoopTimer` owns the pacing of a station: it sleeps to the next absolute deadline
(sleep, then a short spin for the last fraction of a millisecond, because ``time.sleep`` alone
overshoots by tens of microseconds), measures how late each tick started and how long its work
took, and counts deadline misses. A tick that overruns does not cause a burst of catch-up ticks:
the schedule skips to the next deadline in the future and the skipped ticks count as misses.
"""

from __future__ import annotations

import collections
import time

import numpy as np


class MonotonicClock:
    """The real clock: ``time.monotonic`` seconds, sleeping to absolute deadlines."""

    def __init__(self, spin_s: float = 2e-4) -> None:
        self.spin_s = spin_s

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t_s: float) -> None:
        remaining = t_s - time.monotonic()
        if remaining > self.spin_s:
            time.sleep(remaining - self.spin_s)
        while time.monotonic() < t_s:
            time.sleep(0)  # yield the GIL to the network threads while spinning


class LoopStats:
    """Rolling timing figures of a loop (last ``window`` ticks) and totals since start."""

    def __init__(self, period_s: float, window: int = 2000) -> None:
        self.period_s = period_s
        self.lateness = collections.deque(maxlen=window)  # tick start - its deadline [s]
        self.compute = collections.deque(maxlen=window)  # work per tick [s]
        self.starts = collections.deque(maxlen=window)
        self.ticks = 0
        self.misses = 0

    def record(self, deadline: float, start: float, end: float) -> None:
        self.ticks += 1
        self.lateness.append(start - deadline)
        self.compute.append(end - start)
        self.starts.append(start)
        if end > deadline + self.period_s:
            self.misses += 1

    def rate_hz(self) -> float:
        """Ticks per second over the window."""
        if len(self.starts) < 2:
            return 0.0
        span = self.starts[-1] - self.starts[0]
        return (len(self.starts) - 1) / span if span > 0 else 0.0

    def summary(self) -> dict[str, float]:
        """Rate, misses and percentiles in milliseconds."""
        late = np.asarray(self.lateness) * 1e3
        comp = np.asarray(self.compute) * 1e3
        pct = (lambda a, q: float(np.percentile(a, q)) if a.size else 0.0)
        return {
            "rate_hz": self.rate_hz(),
            "ticks": self.ticks,
            "deadline_misses": self.misses,
            "period_error_p50_ms": pct(late, 50),
            "period_error_p99_ms": pct(late, 99),
            "period_error_max_ms": float(late.max()) if late.size else 0.0,
            "compute_p50_ms": pct(comp, 50),
            "compute_max_ms": float(comp.max()) if comp.size else 0.0,
        }


class LoopTimer:
    """Absolute-deadline pacing for a fixed-rate loop.

    Usage::

        timer = LoopTimer(clock, period_s)
        while running:
            t = timer.wait()      # returns at the tick's deadline
            ...work...
            timer.done()
    """

    def __init__(self, clock: MonotonicClock, period_s: float, window: int = 2000) -> None:
        self.clock = clock
        self.period_s = period_s
        self.stats = LoopStats(period_s, window)
        self.deadline = clock.now() + period_s
        self._start = 0.0

    def wait(self) -> float:
        """Sleep to the next deadline; returns the time the tick started."""
        self.clock.sleep_until(self.deadline)
        self._start = self.clock.now()
        return self._start

    def done(self) -> None:
        """Close the tick: record its timing and schedule the next deadline."""
        end = self.clock.now()
        self.stats.record(self.deadline, self._start, end)
        self.deadline += self.period_s
        if end > self.deadline:  # overran: skip to the next deadline still ahead
            skipped = int((end - self.deadline) / self.period_s) + 1
            self.stats.misses += skipped - 1 if skipped > 1 else 0
            self.deadline += skipped * self.period_s
