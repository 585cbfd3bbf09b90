"""Real station processes over real Zenoh on loopback, for the tests and the benchmarks.

Every test rig gets its own free TCP ports and rig name, scouting stays off, and every process
and session is closed at the end, whatever happened.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from protocol import keys
from protocol.messages import Telemetry
from services.demo import stop_all

ROOT = Path(__file__).resolve().parents[2]
#: Stations started here run their loop under SCHED_FIFO when we may (root): the tests check
#: behaviour, and on a shared 2-core machine a normal-priority loop is at the mercy of whatever else
#: runs. TELEOP_TEST_NORMAL_PRIORITY=1 turns it off; `teleop bench loop` measures both.
REALTIME = os.geteuid() == 0 and not os.environ.get("TELEOP_TEST_NORMAL_PRIORITY")

#: How much longer than on an idle machine a readiness wait may take before it is a failure (a
#: loaded 2-core machine starts a station and a browser page several times slower). Waits return as
#: soon as the thing waited for is there, so this costs nothing when it works.
PATIENCE = float(os.environ.get("TELEOP_TEST_PATIENCE", "3"))


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Rig:
    """Ports, rig name and the processes of one test setup."""

    def __init__(self) -> None:
        self.name = "t" + uuid.uuid4().hex[:8]
        self.ports = {"master": free_port(), "slave": free_port()}
        self.procs: dict[str, subprocess.Popen[str]] = {}

    def endpoint(self, side: str) -> str:
        return f"tcp/127.0.0.1:{self.ports[side]}"

    def station_args(self, side: str) -> list[str]:
        other = "slave" if side == "master" else "master"
        return [side, "--rig", self.name, "--listen", self.endpoint(side), "--connect", self.endpoint(other)]

    def tool_args(self) -> list[str]:
        return ["--rig", self.name, "--connect", self.endpoint("master"), "--connect", self.endpoint("slave")]

    def start(self, side: str, *extra: str) -> subprocess.Popen[str]:
        if REALTIME and "--rt-priority" not in extra:
            extra = (*extra, "--rt-priority", "50")
        p = subprocess.Popen(
            [sys.executable, "-m", "services.cli", *self.station_args(side), *extra],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.procs[side] = p
        return p

    def describe(self) -> str:
        """Each station's state: running, or its exit status and the end of what it printed."""
        out = []
        for side, p in self.procs.items():
            if p.poll() is None:
                out.append(f"{side}: running")
            else:
                err = (p.stderr.read() if p.stderr else "")[-800:]
                out.append(f"{side}: exited {p.returncode}: {err!r}")
        return "; ".join(out)

    def stop_all(self) -> None:
        stop_all(list(self.procs.values()))  # type: ignore[arg-type]
        self.procs.clear()

    def session(self) -> Any:
        c = zenoh.Config()
        c.insert_json5("mode", '"peer"')
        c.insert_json5("listen/endpoints", "[]")
        c.insert_json5("connect/endpoints", json.dumps([self.endpoint("master"), self.endpoint("slave")]))
        c.insert_json5("scouting/multicast/enabled", "false")
        return zenoh.open(c)


def cpu_s(pid: int) -> float:
    """CPU seconds (user + system) a process has used so far, all its threads (Linux)."""
    with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def thread_cpu(pid: int) -> dict[int, tuple[str, float, int]]:
    """Each thread of a process now: its name, the CPU seconds it has run (the scheduler's own
    count, ``/proc/PID/task/TID/schedstat``, not the clock ticks of ``stat``) and how many times it
    has gone to sleep (voluntary context switches: its wake-ups). Threads that end meanwhile are
    left out (Linux)."""
    out: dict[int, tuple[str, float, int]] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        base = f"/proc/{pid}/task/{tid}"
        try:
            with open(f"{base}/comm", encoding="utf-8", errors="replace") as f:
                name = f.read().strip()
            with open(f"{base}/schedstat", encoding="ascii") as f:
                run_ns = int(f.read().split()[0])
            with open(f"{base}/status", encoding="ascii", errors="replace") as f:
                status = f.read()
        except OSError:  # the thread ended while we read it
            continue
        sleeps = int(status.split("voluntary_ctxt_switches:", 1)[1].split()[0])
        out[int(tid)] = (name, run_ns / 1e9, sleeps)
    return out


#: Zenoh's runtime threads, by the names it gives them (``tx-0``, ``rx-1``, ``acc-0``, ...).
ZENOH_THREADS = ("tx-", "rx-", "acc-", "app-", "net-")


def thread_split(
    pid: int, before: dict[int, tuple[str, float, int]], after: dict[int, tuple[str, float, int]], seconds: float
) -> dict[str, tuple[float, float]]:
    """A station's CPU [% of a core] and wake-ups [per second] between two :func:`thread_cpu`
    readings, by kind of thread: the loop (the main thread), Zenoh's runtime, and the rest (the
    interpreter's other threads: Zenoh's callback thread, telemetry, control)."""
    out = {"loop": [0.0, 0.0], "zenoh": [0.0, 0.0], "other": [0.0, 0.0]}
    for tid, (name, run_s, sleeps) in after.items():
        _, run0, sleeps0 = before.get(tid, (name, 0.0, 0))
        kind = "loop" if tid == pid else "zenoh" if name.startswith(ZENOH_THREADS) else "other"
        out[kind][0] += (run_s - run0) / seconds * 100
        out[kind][1] += (sleeps - sleeps0) / seconds
    return {k: (v[0], v[1]) for k, v in out.items()}


def http_ok(port: int, host: str = "127.0.0.1") -> bool:
    """Whether ``http://host:port/`` answers 200."""
    import urllib.request

    try:
        with urllib.request.urlopen(f"http://{host}:{port}/", timeout=1.0) as r:
            return bool(r.status == 200)
    except OSError:
        return False


def teleop(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    """Run a `teleop` command to completion."""
    return subprocess.run(
        [sys.executable, "-m", "services.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def wait_until(pred: Any, timeout: float, every: float = 0.05, what: str = "condition") -> Any:
    """``pred()``'s first true value, polled every ``every`` s; an AssertionError naming ``what``
    after ``timeout`` s (times :data:`PATIENCE`: a bound on failure, not a timing verdict)."""
    end = time.monotonic() + timeout * PATIENCE
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(every)
    raise AssertionError(f"timed out after {timeout * PATIENCE:g} s waiting for {what}")


def wait_linked(session: Any, rig: str, online_s: float = 30.0, link_s: float = 15.0) -> None:
    """Both stations of ``rig`` online, then both links ``ok`` (an AssertionError naming which
    wait timed out)."""
    from protocol.client import ask, online

    wait_until(lambda: online(session, rig) == set(keys.SIDES), online_s, 0.2, f"rig {rig}: both stations online")
    wait_until(
        lambda: all(ask(session, rig, s, "status").data.get("link") == "ok" for s in keys.SIDES),
        link_s,
        0.1,
        f"rig {rig}: both links ok",
    )


def arm_linked(session: Any, rig: str, attempts: int = 3) -> tuple[bool, str]:
    """Arm both stations of a linked rig (:func:`protocol.client.arm`), as a user does: when a
    station refuses because its link blinked between the check and the request (a loaded machine),
    wait for both links again and ask again, up to ``attempts`` times, saying so on stdout."""
    from protocol.client import arm, ask

    ok, line = arm(session, rig)
    for _ in range(attempts - 1):
        if ok or "no fresh samples" not in line:
            break
        trips = {s: ask(session, rig, s, "status").data.get("link_trips") for s in keys.SIDES}
        print(f"rig {rig}: {line}; link trips {trips}; arming again once both links are ok", flush=True)
        wait_linked(session, rig)
        ok, line = arm(session, rig)
    return ok, line


class TelemetryLog:
    """Collects both stations' telemetry from a session subscription (thread-safe appends)."""

    def __init__(self, session: Any, rig: str) -> None:
        self.batches: dict[str, list[Telemetry]] = {"master": [], "slave": []}
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(keys.telemetry(rig), self._on)

    def _on(self, s: Any) -> None:
        t = Telemetry.decode(s.payload.to_bytes())
        with self._lock:
            self.batches[t.side].append(t)

    def series(self, side: str) -> dict[str, np.ndarray]:
        """Concatenated channels, plus ``mono`` = absolute monotonic time (one host)."""
        with self._lock:
            batches = list(self.batches[side])
        if not batches:
            return {}
        out = {k: np.concatenate([b.channels[k].astype(float) for b in batches]) for k in batches[0].channels}
        # each batch against its own process's start (a restarted station has a new one)
        out["mono"] = np.concatenate(
            [b.channels["t_s"].astype(float) + b.status.get("t_start_mono", 0.0) for b in batches]
        )
        return out

    def last_status(self, side: str) -> dict[str, Any]:
        with self._lock:
            return dict(self.batches[side][-1].status) if self.batches[side] else {}

    def close(self) -> None:
        self.sub.undeclare()


@contextlib.contextmanager
def running_rig(*extra: str, slave_args: tuple[str, ...] = (), arm: bool = True) -> Iterator[tuple[Rig, Any]]:
    """Master and slave running on fresh ports, linked and armed (``arm``); yields the rig and an
    open tool session.

    ``extra`` goes to both stations, ``slave_args`` to the slave only.
    """
    rig = Rig()
    rig.start("master", *extra)
    rig.start("slave", *extra, *slave_args)
    session = rig.session()
    try:
        try:
            wait_linked(session, rig.name)
        except AssertionError as err:
            raise AssertionError(f"{err}; {rig.describe()}") from None
        if arm:  # as a user does: the stations start disarmed (bilateral/arming.py)
            ok, line = arm_linked(session, rig.name)
            assert ok, f"{line}; {rig.describe()}"
        yield rig, session
    finally:
        session.close()
        rig.stop_all()
