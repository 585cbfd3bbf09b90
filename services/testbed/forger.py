"""An attacker on a sample key that is not polite: it listens to the real stream first, so its
forgeries carry the live epoch, the next sequence number and a current stamp, and only the
fields it means to attack are wrong.

"Next" and "current" are where the sender is *now*, not where the newest sample it heard was: the
forger learns the sender's period and its clock's offset (the smallest arrival minus stamp, as the
door does) and extrapolates, so a forger whose own process is slow (a loaded machine) still lands
ahead of the real stream instead of behind it."""

from __future__ import annotations

import copy
import threading
import time
from typing import Any

from bilateral.sample import Sample
from protocol import keys
from protocol.messages import ControlSample


class Forger:
    """Forges samples on ``direction`` ("m2s" or "s2m") of ``rig`` from the newest real one."""

    def __init__(self, session: Any, rig: str, direction: str) -> None:
        self.session = session
        self.key = keys.samples(rig, direction)
        self._lock = threading.Lock()
        self.newest: Sample | None = None
        self._mine: set[tuple[int, int, float]] = set()  # (a local subscriber also hears our own puts)
        self.period_s = 0.005  # the sender's, learnt from its samples
        self.offset_s = float("inf")  # arrival here minus the sender's stamp, at best
        self.sub = session.declare_subscriber(self.key, self._on)

    def _on(self, zs: Any) -> None:
        arrived = time.monotonic()
        try:
            s = ControlSample.decode(zs.payload.to_bytes())
        except Exception:
            return
        with self._lock:
            if (s.epoch, s.seq, s.t_s) in self._mine:
                return
            old = self.newest
            if old is None or s.epoch != old.epoch or s.seq > old.seq:
                if old is not None and s.epoch == old.epoch and s.t_s > old.t_s:
                    self.period_s = (s.t_s - old.t_s) / (s.seq - old.seq)
                if old is not None and s.epoch != old.epoch:
                    self.offset_s = float("inf")
                self.offset_s = min(self.offset_s, arrived - s.t_s)
                self.newest = s

    def wait(self, timeout_s: float = 10.0) -> Sample:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self._lock:
                if self.newest is not None:
                    return copy.copy(self.newest)
            time.sleep(0.01)
        raise AssertionError(f"no real sample seen on {self.key}")

    def forge(self, ahead_s: float = 0.0, seq_step: int = 1, **fields: Any) -> Sample:
        """Put one forgery: the newest real sample with ``fields`` replaced, ``seq_step`` ahead in
        sequence and ``ahead_s`` ahead in time (as if sent just now). Ahead of the real stream, the
        energies are extrapolated as a careful attacker would (0.1 J more: above what the real
        samples in between reach, below what a port can gain in a tick), so only what it means to
        attack is wrong."""
        s = self.wait()
        with self._lock:  # the ticks the sender has made since its newest sample heard here
            elapsed = time.monotonic() - self.offset_s - s.t_s
            ticks = max(0, int(elapsed / self.period_s))  # (the period is learnt only from a later stamp)
        s.seq += ticks + seq_step
        s.t_s += ticks * self.period_s + 0.001 + ahead_s
        if ticks + seq_step > 1:
            s.e_in_j += 0.1
            s.e_out_j += 0.1
        for k, v in fields.items():
            setattr(s, k, v)
        self.put(s)
        return s

    def put(self, s: Sample) -> None:
        with self._lock:
            self._mine.add((s.epoch, s.seq, s.t_s))
        self.session.put(self.key, ControlSample.encode(s))

    def close(self) -> None:
        self.sub.undeclare()
