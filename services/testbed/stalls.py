"""When this machine stops: a small process that sleeps a few milliseconds at a time and reports
every wake-up later than a threshold.

On a shared VM the host can stop every vCPU at once (its CPU quota for the guest spent, another
guest's turn). Every station on the machine then stalls together, and a link with a 100 ms margin
trips for a reason outside the code. Measured on the development VM: a Python loop of 5 ms sleeps,
under SCHED_FIFO or not, woke about 100 ms late once or twice a minute while two busy processes
kept both cores full, and never with one. The test report prints the stalls inside a failed
real-time test's window beside the failure (tests/conftest.py).

Run as ``python -m services.testbed.stalls [THRESHOLD_S]``: one line per late wake-up on stdout,
``<monotonic time it was due> <how late> [s]``; it exits when its parent does.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

#: The loop's sleep [s] and the lateness [s] worth a line.
PERIOD_S = 0.005
THRESHOLD_S = 0.02
#: A stop at least this long can trip a link [s]: the watchdog's margin is 100 ms beyond the delay, and
#: after a stop of L the newest sample is L plus up to a period and its transport old. Half the margin
#: errs towards counting a stop that could not have tripped, never against one that did.
LINK_STOP_S = 0.05


def main(threshold_s: float = THRESHOLD_S) -> None:
    try:  # above the stations' loops (priority 50): a stall it sees is the machine's, not its own
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(60))
    except (AttributeError, OSError):
        pass  # not root: it measures at normal priority (a busy machine then shows as stalls too)
    parent = os.getppid()
    due = time.monotonic() + PERIOD_S
    while os.getppid() == parent:
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        now = time.monotonic()
        if now - due > threshold_s:
            print(f"{due:.6f} {now - due:.6f}", flush=True)
        due = max(due + PERIOD_S, now)


class StallWatch:
    """The stall process, started here, and the stalls it reported (thread-safe reads)."""

    def __init__(self, threshold_s: float = THRESHOLD_S) -> None:
        self.threshold_s = threshold_s
        self.stalls: list[tuple[float, float]] = []
        self._lock = threading.Lock()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "services.testbed.stalls", str(threshold_s)],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        self.pid = self._proc.pid
        threading.Thread(target=self._read, name="stall-watch", daemon=True).start()

    def _read(self) -> None:
        assert self._proc.stdout is not None
        for line in self._proc.stdout:
            due, late = (float(x) for x in line.split())
            with self._lock:
                self.stalls.append((due, late))

    def between(self, t0: float, t1: float) -> list[tuple[float, float]]:
        """The stalls that began in [t0, t1] on the monotonic clock: (due, late) pairs."""
        with self._lock:
            return [(d, late) for d, late in self.stalls if t0 <= d <= t1]

    def link_stops(self, t0: float, t1: float) -> int:
        """How many stops that began in [t0, t1] were long enough to trip a link (LINK_STOP_S): each
        trips both stations' links at most once, so a test whose claim is an unbroken link allows
        that many trips per side, and no more."""
        return sum(1 for _, late in self.between(t0, t1) if late >= LINK_STOP_S)

    def trips_allowed(self, t0: float, what: str) -> int:
        """:meth:`link_stops` from ``t0`` until now: the trips per side a test whose claim is an
        unbroken link allows since ``t0``; printed with ``what`` when there are any."""
        n = self.link_stops(t0, time.monotonic())
        if n:
            print(f"{what}: the machine as a whole stopped {n} time(s) for >= {LINK_STOP_S * 1e3:.0f} ms meanwhile")
        return n

    def describe(self, t0: float, t1: float) -> str:
        """One line for a test report: the stalls that began in [t0, t1] (t0: when the test began)."""
        seen, ms = self.between(t0, t1), self.threshold_s * 1e3
        if not seen:
            return f"the machine never stopped for more than {ms:.0f} ms during this test"
        worst = max(seen, key=lambda s: s[1])
        return (
            f"the machine stopped {len(seen)} time(s) for more than {ms:.0f} ms during this test "
            f"(the longest {worst[1] * 1e3:.0f} ms, {worst[0] - t0:.1f} s after it began): every process on it "
            "stalled at once, as a link loss does"
        )

    def close(self) -> None:
        self._proc.kill()
        self._proc.wait()


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else THRESHOLD_S)
