"""The Zenoh side of a station's link: samples to and from the wire, and the inbound path.

Inbound: Zenoh callback -> bounded inbox -> (loop) decode and validate -> the same
:class:`bilateral.link.DelayLine` the simulator uses -> the newest released sample.
"""

from __future__ import annotations

import collections
import logging
import time
from collections.abc import Callable
from typing import Any

from bilateral.config import LinkParams
from bilateral.link import DelayLine, Freshness, Received
from bilateral.station import Sample
from protocol.messages import ControlSample, DecodeError
from services.loop import MonotonicClock

log = logging.getLogger(__name__)


_FIELDS = Sample.__slots__


def to_wire(s: Sample) -> bytes:
    return ControlSample(*(getattr(s, k) for k in _FIELDS)).encode()


def from_wire(c: ControlSample) -> Sample:
    return Sample(*(getattr(c, k) for k in _FIELDS))


class ZenohLink:
    """Inbound samples: Zenoh callback -> bounded inbox -> (loop) decode -> delay line -> newest.

    The callback only stamps the arrival time and appends the raw bytes (about a microsecond
    under the interpreter lock); decoding and validation run in the loop, at most ``PER_TICK``
    payloads a tick, so a flood costs the loop a bounded amount of time. The inbox keeps the
    newest ``INBOX`` payloads; anything pushed out is counted as ``overflow``, so every message
    that ever arrived is either used or counted under a drop reason. Freshness is judged by the
    sender's clock (:class:`bilateral.link.Freshness`): a backlog delivered at once after a stall
    or a partition is stale and dropped, so it is never replayed in fast forward; out-of-order
    samples are dropped too.
    """

    INBOX = 1024
    PER_TICK = 64

    def __init__(self, clock: MonotonicClock, link: LinkParams, direction: str, seed: int = 0,
                 max_late_s: float = 0.1, plausible: Callable[[Sample], bool] = lambda s: True) -> None:
        self.direction = direction  # the inbound direction this link emulates ("m2s" at the slave)
        self.line: DelayLine[Sample] = DelayLine(clock, seed=seed)
        self.freshness = Freshness(max_late_s)
        self.plausible = plausible
        self.configure(link)
        self._inbox: collections.deque[tuple[bytes, float]] = collections.deque(maxlen=self.INBOX)
        self.received = 0
        self.drops: collections.Counter[str] = collections.Counter()
        self._overflow = 0  # written by the callback thread only
        self.refused = ""  # why a peer's samples are refused as a whole (an old schema version)

    def configure(self, link: LinkParams) -> None:
        """Apply this direction's delay, the jitter and the loss."""
        delay = link.m2s_delay_s if self.direction == "m2s" else link.s2m_delay_s
        self.line.configure(delay, link.jitter_s, link.loss)

    def on_sample(self, zsample: Any) -> None:
        """Zenoh callback: stamp and hand over the raw payload. Never raises."""
        try:
            if len(self._inbox) >= self.INBOX:
                self._overflow += 1
            self._inbox.append((zsample.payload.to_bytes(), time.monotonic()))
        except Exception:
            self._overflow += 1

    def accept(self, payload: bytes, arrived_s: float) -> None:
        """Decode and validate one payload; a good one enters the delay line. Never raises."""
        try:
            c = ControlSample.decode(payload)
        except DecodeError as err:
            self.drops[err.reason] += 1
            if err.reason == "wrong_version" and self.drops[err.reason] == 1:
                log.warning("samples refused: %s", err)  # once: the count is in the status
                self.refused = str(err)
            return
        except Exception:  # the loop must not die of its input
            self.drops["undecodable"] += 1
            return
        sample = from_wire(c)
        if not self.plausible(sample):
            self.drops["implausible"] += 1
            return
        stale = self.freshness.check(c.seq, c.t_s, arrived_s)
        if stale is not None:
            self.drops[stale] += 1
            return
        self.received += 1
        self.refused = ""  # a peer speaking this version again (or a forged message earlier)
        # stamped by the sender's clock: a sample that waited in a queue is as old as it is
        self.line.send(sample, min(arrived_s, self.freshness.arrival_s))

    def poll(self) -> Received[Sample] | None:
        """(Loop) take in up to ``PER_TICK`` arrivals; the newest released sample."""
        inbox = self._inbox
        for _ in range(min(len(inbox), self.PER_TICK)):
            payload, arrived = inbox.popleft()
            self.accept(payload, arrived)
        if self._overflow:
            self.drops["overflow"] = self._overflow
        return self.line.latest()
