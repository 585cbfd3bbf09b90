"""A station's telemetry thread: batches of per-tick rows out to Zenoh, loop timing summarised.

The loop hands over a batch (its record's ticks as they were appended, and the loop's timing)
through a queue and never waits; this thread makes the columns, computes the last two seconds'
timing percentiles (off the loop thread), encodes and publishes.
"""

from __future__ import annotations

import collections
import logging
import queue
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from bilateral.record import columns
from protocol.messages import Telemetry

log = logging.getLogger("teleop.telemetry")

#: Batches per second on the wire.
TELEMETRY_HZ = 50.0

#: What the loop hands over: its record's ticks (Record.take), each tick's lateness and compute time.
Batch = tuple[list[list[float]], list[float], list[float]]


def publish_telemetry(
    side: str,
    period_s: float,
    rows_q: queue.SimpleQueue[Batch | None],
    publisher: Any,
    snapshot: Callable[[], dict[str, Any]],
    set_timing: Callable[[dict[str, float]], None],
) -> None:
    """Publish batches from ``rows_q`` until it yields None; report timing through ``set_timing``.

    Args:
        side: "master" or "slave".
        period_s: The loop's control period.
        rows_q: Batches from the loop (None: stop).
        publisher: The Zenoh publisher of ``telemetry/<side>``.
        snapshot: The station's status snapshot, sent with each batch.
        set_timing: Receives the loop-timing summary (rate, period error and compute percentiles).
    """
    seq = 0
    window = max(100, int(2.0 / period_s))  # last 2 s of ticks
    late: collections.deque[float] = collections.deque(maxlen=window)
    comp: collections.deque[float] = collections.deque(maxlen=window)
    starts: collections.deque[float] = collections.deque(maxlen=window)
    last_summary = 0.0
    while True:
        batch = rows_q.get()
        if batch is None:
            return
        ticks, late_s, compute_s = batch
        rows = columns(ticks)
        rows["late_s"], rows["compute_s"] = late_s, compute_s
        late.extend(late_s)
        comp.extend(compute_s)
        starts.extend(rows["t_s"])
        now = time.monotonic()
        if now - last_summary >= 0.5:
            last_summary = now
            lat, cmp_ = np.asarray(late), np.asarray(comp)
            span = starts[-1] - starts[0] if len(starts) > 1 else 0.0
            set_timing(
                {
                    "rate_hz": (len(starts) - 1) / span if span > 0 else 0.0,
                    "period_error_p50_s": float(np.percentile(lat, 50)),
                    "period_error_p99_s": float(np.percentile(lat, 99)),
                    "period_error_max_s": float(lat.max()),
                    "compute_p50_s": float(np.percentile(cmp_, 50)),
                    "compute_max_s": float(cmp_.max()),
                }
            )
        msg = Telemetry(side, seq, {k: np.asarray(v, dtype=np.float32) for k, v in rows.items()}, snapshot())
        try:
            publisher.put(msg.encode())
        except Exception as err:
            log.warning("teleop %s: telemetry publish failed: %r", side, err)
        seq += 1
