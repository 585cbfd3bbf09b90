"""The dashboard's data side, pure (no Viser, no Zenoh): rolling telemetry buffers, running
metrics, decimation. Unit-tested on their own."""

from __future__ import annotations

import collections
import math
from typing import Any

import numpy as np

from bilateral.metrics import RunningErrors
from bilateral.record import FIELDS
from protocol.messages import Telemetry

MAX_POINTS = 250  # per series and refresh: enough for a 10-30 s window, ~1/4 of the bandwidth of 1000


class SideBuffer:
    """Rolling store of one station's telemetry rows on the dashboard's clock."""

    def __init__(self, seconds: float = 130.0, max_rate_hz: float = 1000.0) -> None:
        self.cap = int(seconds * max_rate_hz)
        self.data: dict[str, np.ndarray] = {}
        self.t = np.zeros(self.cap)
        self.n = 0  # rows written in total
        self.offsets: collections.deque[float] = collections.deque(maxlen=100)
        self.status: dict[str, Any] = {}
        self.last_arrival = 0.0
        self.unknown_channels = 0  # channel names outside the schema, seen and ignored

    def add(self, tm: Telemetry, arrival: float) -> bool:
        """Store a batch; False (and nothing stored) for one the dashboard cannot place in time.
        Channels outside :data:`CHANNELS` are ignored and counted (:attr:`unknown_channels`)."""
        if "t_s" not in tm.channels:
            return False
        t_s = tm.channels["t_s"].astype(np.float64)
        if t_s.size == 0 or not np.all(np.isfinite(t_s)) or np.any(np.diff(t_s) < 0):
            return False
        self.offsets.append(arrival - float(t_s[-1]))
        offset = min(self.offsets)
        # every channel the page may show exists from the start (NaN until sent): a first batch
        # missing channels blinds nothing, and a name outside the schema allocates nothing
        if not self.data:
            self.data = {name: np.full(self.cap, np.nan, dtype=np.float32) for name in CHANNELS}
        self.unknown_channels += sum(1 for name in tm.channels if name not in self.data)
        k = t_s.size
        idx = (self.n + np.arange(k)) % self.cap
        self.t[idx] = t_s + offset
        for name, arr in tm.channels.items():
            if name in self.data:
                self.data[name][idx] = arr
        self.n += k
        self.status = tm.status
        self.last_arrival = arrival
        return True

    def latest(self, name: str) -> float:
        """The newest value of one channel (NaN before any)."""
        if self.n == 0 or name not in getattr(self, "data", {}):
            return math.nan
        return float(self.data[name][(self.n - 1) % self.cap])

    def window(self, t0: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Rows newer than ``t0``, oldest first."""
        m = min(self.n, self.cap)
        if m == 0:
            return np.zeros(0), {}
        start = self.n - m
        idx = (start + np.arange(m)) % self.cap
        t = self.t[idx]
        keep = t >= t0
        return t[keep], {k: v[idx][keep] for k, v in self.data.items()}


class RunningMetrics:
    """The paper's errors since the current scenario began: :class:`bilateral.metrics.RunningErrors`
    fed only the samples not seen yet, rendered as a table."""

    def __init__(self) -> None:
        self.errors = RunningErrors()
        self.reset("")

    def reset(self, scenario: str) -> None:
        self.scenario = scenario
        self.errors.reset()
        self.t_done = -math.inf

    def update(self, t: np.ndarray, th_d: np.ndarray, th_m: np.ndarray, th_s: np.ndarray) -> None:
        new = t > self.t_done
        if not new.any():
            return
        self.errors.add(th_d[new], th_m[new], th_s[new])
        self.t_done = float(t[new][-1])

    def table(self) -> str:
        if not self.errors.count:
            return "_no data yet_"
        v = self.errors.value()
        rows = ["| error | L2[e] (deg) | e_max (deg) |", "|---|---:|---:|"]
        for k, label in (("ms", "θm − θs"), ("ds", "θd − θs"), ("dm", "θd − θm")):
            rows.append(f"| {label} | {v[f'l2_{k}_deg']:.4f} | {v[f'emax_{k}_deg']:.4f} |")
        return "\n".join(rows)


def decimate(n: int) -> int:
    """Stride that keeps at most MAX_POINTS of ``n`` samples."""
    return max(1, int(math.ceil(n / MAX_POINTS)))


def plottable(ys: tuple[np.ndarray, ...]) -> list[np.ndarray]:
    """The series of one plot as uPlot can draw them: no NaN.

    uPlot takes NaN as a number: one NaN in any series makes the whole plot's y-range NaN and the
    plot draws nothing (in free space the operator's hand intent is NaN, and it blanked the angles
    plot). A series NaN only earlier in the window (before the first echo, or in the scenario
    before) holds its nearest value there. A series whose newest value is NaN does not apply now
    (no hand in free space): it is drawn as an exact copy of the last series that applies, which is
    drawn after it and covers it, so it adds no line and does not move the range; the page puts
    the series that may not apply (the hand's intent, the true torques a real rig lacks) before one
    that always does. (Hiding a series by changing the chart's series at run time froze the chart's
    scales in the browser.)
    """
    out: list[np.ndarray] = []
    absent: list[bool] = []
    for y in ys:
        y = np.asarray(y, dtype=np.float32)
        ok = np.isfinite(y)
        absent.append(y.size == 0 or not bool(ok[-1]))
        if absent[-1] or ok.all():
            out.append(y)
        else:
            idx = np.arange(y.size)
            out.append(np.interp(idx, idx[ok], y[ok]).astype(np.float32))
    for i in range(len(out)):
        if absent[i]:
            later = [j for j in range(len(out) - 1, i, -1) if not absent[j]]
            cover = later[0] if later else next((j for j in range(i) if not absent[j]), None)
            out[i] = out[cover].copy() if cover is not None else np.zeros(out[i].shape, dtype=np.float32)
    return out


#: Characters that mean something to the page's Markdown (and, through it, to HTML).
_MARKDOWN = set("\\`*_{}[]()<>#+-.!|~&\"'=$%:/")


def esc(value: Any, limit: int = 160) -> str:
    """A station's text as the page shows it: only text. The page's Markdown renders raw HTML (an
    ``<iframe srcdoc>`` in a scenario name ran script), so every character that Markdown or HTML
    reads as markup is shown as itself, line breaks become spaces, and the text is cut at
    ``limit`` characters."""
    text = " ".join(str(value).split())
    if len(text) > limit:
        text = text[: limit - 1] + "…"
    out = []
    for ch in text:
        if ch == "<":
            out.append("&lt;")
        elif ch == ">":
            out.append("&gt;")
        elif ch == "&":
            out.append("&amp;")
        elif ch in _MARKDOWN:
            out.append("\\" + ch)
        else:
            out.append(ch)
    return "".join(out)


#: Every telemetry channel a station sends (the record's fields and the loop's timing): the
#: dashboard keeps only these; anything else is counted, never allocated.
CHANNELS = frozenset((*FIELDS, "late_s", "compute_s"))
