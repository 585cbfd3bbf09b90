"""Clocks and links as the stations see them, and the delay line that emulates the network.

A station never reads a clock or a socket itself: its driver (:mod:`bilateral.tick`) hands it
the time and the newest sample its link released. The lock-step simulator uses :class:`SimClock`
and :class:`DelayLine`; the networked stations use a monotonic clock and a Zenoh link that feeds
the same :class:`DelayLine` from its receive callback, so delay, jitter, loss and ordering behave
identically in both modes.
"""

from __future__ import annotations

import collections
import random
from typing import Generic, Protocol, TypeVar

from .kernels import jitable

T = TypeVar("T")

#: A sample due at t is released by a clock reading of t minus this: release times are sums of
#: send times and delays, and ``k Ts + D`` may round one ulp above the tick it is due at.
RELEASE_TOLERANCE_S = 1e-9


class Clock(Protocol):
    """Monotonic time in seconds."""

    def now(self) -> float:
        """Current time [s]."""
        ...

    def sleep_until(self, t_s: float) -> None:
        """Return at (not before) time ``t_s``."""
        ...


class SimClock:
    """Simulated time: ``sleep_until`` jumps there at once."""

    def __init__(self, t0_s: float = 0.0) -> None:
        self.t_s = t0_s

    def now(self) -> float:
        return self.t_s

    def sleep_until(self, t_s: float) -> None:
        if t_s > self.t_s:
            self.t_s = t_s


class Received(Generic[T]):
    """A sample as the receiving station gets it.

    Attributes:
        sample: The payload.
        arrived_s: When it reached the receiver (receiver's clock).
        released_s: When the delay line handed it on (arrival + delay + jitter, order kept).
        budget_s: Delay plus jitter as configured now; the watchdog allows this much age on top
            of its margin.
    """

    __slots__ = ("sample", "arrived_s", "released_s", "budget_s")

    def __init__(self, sample: T, arrived_s: float, released_s: float, budget_s: float) -> None:
        self.sample = sample
        self.arrived_s = arrived_s
        self.released_s = released_s
        self.budget_s = budget_s


@jitable
def release_time(now: float, delay_s: float, jitter_s: float, u: float, last_s: float) -> float:
    """When a sample arriving ``now`` is released: after the delay, moved by the jitter (``u``: a
    uniform draw in [0, 1)), never before it arrived nor before the sample ahead of it."""
    release = now + delay_s
    if jitter_s > 0.0:
        release += jitter_s * (2.0 * u - 1.0)
    if release < now:
        release = now
    if release < last_s:
        release = last_s
    return release


class DelayLine(Generic[T]):
    """Emulated one-way network: delay, uniform jitter, Bernoulli loss, order preserved.

    Delay is applied where a sample is received: it is released at arrival + delay + jitter, but
    never before the sample ahead of it. Loss and jitter draw from a seeded generator so a
    simulation is reproducible.
    """

    def __init__(
        self, clock: Clock, delay_s: float = 0.0, jitter_s: float = 0.0, loss: float = 0.0, seed: int = 0
    ) -> None:
        self.clock = clock
        self._rng = random.Random(seed)
        self._queue: collections.deque[tuple[float, float, T]] = collections.deque()
        self._last_release = -float("inf")
        self._newest: Received[T] | None = None
        self._t_seen = -float("inf")  # the latest clock reading seen (a clock that steps back is rebased)
        self.delay_s, self.jitter_s, self.loss = 0.0, 0.0, 0.0
        self.configure(delay_s, jitter_s, loss)
        self.arrived = 0
        self.lost = 0

    def configure(self, delay_s: float, jitter_s: float = 0.0, loss: float = 0.0) -> None:
        """Change the emulation; samples already queued keep their release times.

        Raises:
            ValueError: Negative delay or jitter, or loss outside [0, 1].
        """
        if not (delay_s >= 0.0 and jitter_s >= 0.0 and 0.0 <= loss <= 1.0):
            raise ValueError(f"bad delay settings: delay {delay_s!r} s, jitter {jitter_s!r} s, loss {loss!r}")
        shorter = float(delay_s) < self.delay_s
        self.delay_s, self.jitter_s, self.loss = float(delay_s), float(jitter_s), float(loss)
        if shorter and self._queue:
            # samples waiting out the old, longer delay are due by the new one: re-time them (in
            # order), or lowering the delay would starve the peer for the old delay's length
            last = -float("inf")
            retimed: collections.deque[tuple[float, float, T]] = collections.deque()
            for release, arrived, sample in self._queue:
                last = max(min(release, arrived + self.delay_s), last)
                retimed.append((last, arrived, sample))
            self._queue = retimed
            self._last_release = last

    def _rebase(self, now: float) -> None:
        """The clock stepped back: everything waiting moves back with it (it keeps its delay)."""
        if now >= self._t_seen:
            self._t_seen = now
            return
        step = now - self._t_seen
        self._t_seen = now
        self._queue = collections.deque((r + step, a + step, x) for r, a, x in self._queue)
        self._last_release += step
        if self._newest is not None:
            self._newest.arrived_s += step
            self._newest.released_s += step

    def send(self, sample: T, arrived_s: float | None = None) -> None:
        """A sample arrives (now, or at ``arrived_s`` on this clock)."""
        self._rebase(self.clock.now())
        now = self.clock.now() if arrived_s is None else arrived_s
        self.arrived += 1
        rng = self._rng
        if self.loss > 0.0 and rng.random() < self.loss:
            self.lost += 1
            return
        u = rng.random() if self.jitter_s > 0.0 else 0.0
        release = self._last_release = release_time(now, self.delay_s, self.jitter_s, u, self._last_release)
        self._queue.append((release, now, sample))

    def latest(self) -> Received[T] | None:
        self._rebase(self.clock.now())
        due = self.clock.now() + RELEASE_TOLERANCE_S
        q = self._queue
        newest = None
        while q and q[0][0] <= due:
            newest = q.popleft()
        if newest is not None:
            self._newest = Received(newest[2], newest[1], newest[0], self.delay_s + self.jitter_s)
        elif self._newest is not None:
            # the budget follows the configuration: raising the delay is not a link loss
            self._newest.budget_s = self.delay_s + self.jitter_s
        return self._newest

    def pending(self) -> int:
        """Samples still held back."""
        return len(self._queue)


class Freshness:
    """Judges each arriving sample by the sender's clock, not by when it happened to arrive.

    Over a link that queues (TCP), a stall of the receiver or a network partition ends with the
    backlog delivered at once, every sample "just arrived". The sender's own time stamp tells them
    apart: ``arrival - sent`` is the clocks' offset plus the transport latency; its running minimum
    is the offset plus the best latency (the minimum relaxes upward slowly, so a drifting clock is
    followed). A sample whose ``arrival - sent`` exceeds that minimum by more than ``max_late_s``
    is stale and is dropped: only fresh samples ever reach the station. Sequence numbers must grow;
    a repeat or a small step back is dropped; a sequence back to at most half of the last one is a
    restarted sender, and the judgement starts over.
    """

    def __init__(self, max_late_s: float, relax_per_s: float = 1e-3) -> None:
        self.max_late_s = max_late_s
        self.relax_per_s = relax_per_s
        self.reset()

    def reset(self) -> None:
        """Forget the sender (a new peer)."""
        self.offset_s: float | None = None
        self.arrival_s = 0.0
        self._t_last = 0.0
        self.last_seq = -1

    def check(self, seq: int, sent_s: float, arrived_s: float) -> str | None:
        """None to accept the sample, else the reason it is dropped (a drop counter's name).

        After an accepted sample, :attr:`arrival_s` is when it would have arrived over the best
        path seen (sender's time + the offset estimate): its age by the sender's clock.
        """
        if seq <= self.last_seq:
            if seq > self.last_seq // 2:
                return "out_of_order"
            self.reset()
        self.last_seq = seq
        offset = arrived_s - sent_s
        if self.offset_s is None:
            self.offset_s = offset
        else:
            relaxed = self.offset_s + self.relax_per_s * max(0.0, arrived_s - self._t_last)
            self.offset_s = min(relaxed, offset)
        self._t_last = arrived_s
        self.arrival_s = sent_s + self.offset_s
        return "stale" if offset - self.offset_s > self.max_late_s else None
