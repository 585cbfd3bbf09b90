"""The Zenoh side of a station's link: samples to and from the wire, and the inbound path.

Inbound: Zenoh callback -> bounded inbox -> (loop) decode -> the same door and delay line the
simulator uses (:class:`bilateral.trust.Receiver`) -> the newest released sample.
"""

from __future__ import annotations

import collections
import logging
from typing import Any

from bilateral.config import LinkParams
from bilateral.link import DelayLine, Received
from bilateral.sample import Sample
from bilateral.trust import Door, Receiver
from protocol.messages import ControlSample, DecodeError
from services.loop import MonotonicClock

log = logging.getLogger(__name__)


def to_wire(s: Sample) -> bytes:
    return ControlSample.encode(s)


class ZenohLink:
    """Inbound samples: Zenoh callback -> bounded inbox -> (loop) decode -> the door -> delay line -> newest.

    The callback only stamps the arrival time and appends the raw bytes (about a microsecond
    under the interpreter lock); decoding and the door (:class:`bilateral.trust.Door`: lineage,
    physics, freshness by the sender's clock) run in the loop, at most ``PER_TICK`` payloads a
    tick, so a flood costs the loop a bounded amount of time. The inbox keeps the newest ``INBOX``
    payloads; anything pushed out is counted as ``overflow``, so every message that ever arrived is
    either used or counted under a drop reason. The lock-step simulator uses the same
    :class:`bilateral.trust.Receiver` behind its in-memory link.
    """

    INBOX = 1024
    PER_TICK = 64

    def __init__(self, clock: MonotonicClock, link: LinkParams, direction: str, door: Door, seed: int = 0) -> None:
        self.direction = direction  # the inbound direction this link emulates ("m2s" at the slave)
        self._now = clock.now  # arrivals are stamped on the station's own clock
        self.line: DelayLine[Sample] = DelayLine(clock, seed=seed)
        self.receiver = Receiver(self.line, door)
        self.door = door
        self.configure(link)
        self._inbox: collections.deque[tuple[bytes, float]] = collections.deque(maxlen=self.INBOX)
        self._overflow = 0  # written by the callback thread only
        self.refused = ""  # why a peer's samples are refused as a whole (an old schema version)
        self.publisher: Any = None  # the outbound Zenoh publisher, once declared
        self.send_errors = 0

    @property
    def received(self) -> int:
        return self.receiver.received

    @property
    def drops(self) -> collections.Counter[str]:
        return self.receiver.drops

    def configure(self, link: LinkParams) -> None:
        """Apply this direction's delay, the jitter and the loss."""
        delay = link.m2s_delay_s if self.direction == "m2s" else link.s2m_delay_s
        self.line.configure(delay, link.jitter_s, link.loss)

    def on_sample(self, zsample: Any) -> None:
        """Zenoh callback: stamp and hand over the raw payload. Never raises."""
        try:
            if len(self._inbox) >= self.INBOX:
                self._overflow += 1
            self._inbox.append((zsample.payload.to_bytes(), self._now()))
        except Exception:
            self._overflow += 1

    def accept(self, payload: bytes, arrived_s: float) -> None:
        """Decode one payload and pass it through the door; a good one enters the delay line.
        Never raises."""
        try:
            sample = ControlSample.decode(payload)
        except DecodeError as err:
            self.drops[err.reason] += 1
            if err.reason == "wrong_version" and self.drops[err.reason] == 1:
                log.warning("samples refused: %s", err)  # once: the count is in the status
                self.refused = str(err)
            return
        except Exception:  # the loop must not die of its input
            self.drops["undecodable"] += 1
            return
        if self.receiver.accept(sample, arrived_s) is None:
            self.refused = ""  # a peer speaking this version again (or a forged message earlier)

    def send(self, sample: Sample, now_s: float) -> None:
        """(Loop) publish this tick's sample. Never raises: the loop keeps its rate, and the
        peer's watchdog notices a sample that did not go out."""
        try:
            self.publisher.put(to_wire(sample))
        except Exception:
            self.send_errors += 1

    def poll(self, now_s: float = 0.0) -> Received[Sample] | None:
        """(Loop) take in up to ``PER_TICK`` arrivals; the newest released sample."""
        inbox = self._inbox
        for _ in range(min(len(inbox), self.PER_TICK)):
            payload, arrived = inbox.popleft()
            self.accept(payload, arrived)
        if self._overflow:
            self.drops["overflow"] = self._overflow
        return self.line.latest()
