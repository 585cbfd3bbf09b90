"""Loop timing of both stations running together (``teleop bench loop``).

Starts a real master and slave on loopback at 200 Hz and then at 1 kHz, collects every tick's
period error (start minus absolute deadline) and compute time from their telemetry, and prints
p50/p99/max, deadline misses per 10,000 ticks, compute per tick and each process's CPU, beside two
bare loops on the same timer (the floor), and how often the machine as a whole stopped meanwhile;
where each station's CPU went by thread (the loop, Zenoh's runtime, the rest) with their wake-ups
a tick, beside what one wake-up costs this machine, measured first; then the same station tick in
one process, back to back and paced (what sleeping between ticks costs the interpreter). Prints,
asserts nothing.
Targets (issue 3): at 1 kHz, p99 period error < 0.25 ms and < 10 misses per 10,000 ticks.
Targets (issue 20): a 200 Hz station within 3 % of a core; at 1 kHz under SCHED_FIFO no more
misses than the bare loops of the same run.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from bilateral import kernels
from protocol.client import ask
from services.testbed.rig import ROOT, TelemetryLog, cpu_s, running_rig, thread_cpu, thread_split
from services.testbed.stalls import StallWatch


def measure(rate_hz: float, seconds: float, extra: tuple[str, ...] = ()) -> list[dict[str, float]]:
    """Per-side timing figures of one run."""
    with running_rig("--rate-hz", str(rate_hz), *(extra or ("--rt-priority", "0"))) as (rig, s):
        time.sleep(1.0)  # let start-up settle
        return timing(rig, s, rate_hz, seconds)


def timing(rig: Any, s: Any, rate_hz: float, seconds: float, during: Any = None) -> list[dict[str, float]]:
    """Both stations' loop figures over the next ``seconds`` (``during()`` runs meanwhile)."""
    before = {side: ask(s, rig.name, side, "status").data for side in ("master", "slave")}
    log = TelemetryLog(s, rig.name)
    pids = {side: rig.procs[side].pid for side in rig.procs}
    threads0 = {side: thread_cpu(pid) for side, pid in pids.items()}
    cpu0, t0 = {side: cpu_s(pid) for side, pid in pids.items()}, time.monotonic()
    if during is not None:
        during(seconds)
    else:
        time.sleep(seconds)
    elapsed = time.monotonic() - t0
    cpu = {side: (cpu_s(pid) - cpu0[side]) / elapsed * 100 for side, pid in pids.items()}
    threads = {side: thread_split(pid, threads0[side], thread_cpu(pid), elapsed) for side, pid in pids.items()}
    log.close()
    after = {side: ask(s, rig.name, side, "status").data for side in ("master", "slave")}
    out = []
    for side in ("master", "slave"):
        ser = log.series(side)
        late = ser["late_s"] * 1e3
        comp = ser["compute_s"] * 1e3
        ticks = after[side]["ticks"] - before[side]["ticks"]
        misses = after[side]["deadline_misses"] - before[side]["deadline_misses"]
        out.append(
            {
                "side": side,
                "rate": rate_hz,
                "ticks": len(late),
                "p50": float(np.percentile(late, 50)),
                "p99": float(np.percentile(late, 99)),
                "max": float(late.max()),
                "misses_per_10k": misses / max(ticks, 1) * 1e4,
                "comp_p50": float(np.percentile(comp, 50)),
                "comp_p99": float(np.percentile(comp, 99)),
                "achieved": after[side]["rate_hz"],
                "cpu": cpu.get(side, float("nan")),
                "threads": threads.get(side, {}),
            }
        )
    return out


WAKE = """
import sys, threading, time
from services.loop import tighten_timer_slack
tighten_timer_slack()  # as the loop thread does
n = int(sys.argv[1])
c = time.process_time()
for _ in range(n):
    time.sleep(0.001)
sleep_us = (time.process_time() - c) / n * 1e6
a, b = threading.Semaphore(0), threading.Semaphore(0)
def peer():
    for _ in range(n):
        a.acquire()
        b.release()
t = threading.Thread(target=peer)
t.start()
c = time.process_time()
for _ in range(n):
    a.release()
    b.acquire()
t.join()
print(sleep_us, (time.process_time() - c) / (2 * n) * 1e6)
"""


def wake_cost(n: int) -> tuple[float, float]:
    """CPU [µs] of one wake-up on this machine: a timed 1 ms sleep (the loop's kind), and one
    thread woken by another (the kind a network thread and a callback thread pay per sample)."""
    import subprocess

    out = subprocess.run([sys.executable, "-c", WAKE, str(n)], capture_output=True, text=True, check=True, cwd=ROOT)
    sleep_us, handoff_us = (float(v) for v in out.stdout.split())
    return sleep_us, handoff_us


def print_threads(rows: list[dict[str, Any]], wake_us: float) -> None:
    """Where each station's CPU went, by thread, and what its wake-ups alone cost here."""
    print(
        "| station | rate (Hz) | process CPU (% of a core) | loop thread: % (µs a tick) | Zenoh's threads: % "
        "(wake-ups a tick) | other threads: % (wake-ups a tick) | wake-ups a tick in all | "
        f"their cost alone at {wake_us:.0f} µs each (% of a core) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        th = r.get("threads")
        if not th:
            continue
        rate = r["rate"]
        loop, zen, other = th["loop"], th["zenoh"], th["other"]
        wakes = (loop[1] + zen[1] + other[1]) / rate
        print(
            f"| {r['side']} | {rate:g} | {r['cpu']:.1f} | {loop[0]:.1f} ({loop[0] / 100 / rate * 1e6:.0f}) | "
            f"{zen[0]:.1f} ({zen[1] / rate:.1f}) | {other[0]:.1f} ({other[1] / rate:.1f}) | {wakes:.1f} | "
            f"{wakes * wake_us * rate / 1e4:.1f} |"
        )
    print()


def print_table(rows: list[dict[str, Any]], title: str) -> None:
    stops = any("stops" in r for r in rows)  # (measured by bench loop only)
    print(f"## {title}\n")
    print(
        "| station | rate (Hz) | achieved | ticks | period error p50 (ms) | p99 (ms) | max (ms) | "
        "misses / 10k ticks | compute p50 (ms) | compute p99 (ms) | process CPU (% of a core) |"
        + (" machine stops |" if stops else "")
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|" + ("---:|" if stops else ""))
    for r in rows:
        print(
            f"| {r['side']} | {r['rate']:g} | {r['achieved']:.1f} | {r['ticks']} | {r['p50']:.3f} | {r['p99']:.3f} | "
            f"{r['max']:.3f} | {r['misses_per_10k']:.1f} | {r['comp_p50']:.3f} | {r['comp_p99']:.3f} | {r['cpu']:.1f} |"
            + (f" {r.get('stops', '')} |" if stops else "")
        )
    print()


BARE = """
import os, sys, time
from services.loop import LoopTimer, MonotonicClock
if sys.argv[2] == "fifo":
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
timer = LoopTimer(MonotonicClock(), 1.0 / float(sys.argv[1]))
late = []
c0, t0 = time.process_time(), time.monotonic()
for _ in range(int(sys.argv[3])):
    late.append(timer.wait() - timer.deadline)
    x = sum(range(300))  # ~10 us of work
    timer.done()
cpu = (time.process_time() - c0) / (time.monotonic() - t0) * 100
print(timer.stats.misses, cpu, " ".join(f"{v:.7f}" for v in late))
"""


BARE_ZENOH = """
import collections, json, os, sys, time
import zenoh
from services.loop import LoopTimer, MonotonicClock
rate, sched, ticks, me, peer, size = float(sys.argv[1]), sys.argv[2], int(sys.argv[3]), *sys.argv[4:6], int(sys.argv[6])
c = zenoh.Config()
c.insert_json5("mode", '"peer"')
c.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{me}"]))
c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{peer}"]))
c.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(c)
inbox = collections.deque(maxlen=1024)
pub = s.declare_publisher(
    f"bench/bare/{me}", express=True, priority=zenoh.Priority.REAL_TIME,
    congestion_control=zenoh.CongestionControl.DROP,
)
sub = s.declare_subscriber(f"bench/bare/{peer}", lambda z: inbox.append((z.payload.to_bytes(), time.monotonic())))
time.sleep(1.5)  # both sessions up and linked
if sched == "fifo":
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
payload = bytes(size)
timer = LoopTimer(MonotonicClock(), 1.0 / rate)
late, got = [], 0
c0, t0 = time.process_time(), time.monotonic()
for _ in range(ticks):
    late.append(timer.wait() - timer.deadline)
    while inbox:
        inbox.popleft()
        got += 1
    pub.put(payload)
    timer.done()
cpu = (time.process_time() - c0) / (time.monotonic() - t0) * 100
time.sleep(0.5)  # the peer's last samples
sub.undeclare(); pub.undeclare(); s.close()
print(timer.stats.misses, cpu, " ".join(f"{v:.7f}" for v in late))
"""


def bare_zenoh_loops(rate_hz: float, ticks: int, sched: str) -> list[dict[str, float]]:
    """The floor with the wire: the same timer and, each tick, one sample-sized put and the peer's
    arrivals taken from a callback's inbox, two Zenoh peers as the stations are, nothing else."""
    from bilateral.sample import Sample
    from protocol.messages import ControlSample
    from services.testbed.rig import free_port

    size = len(ControlSample.encode(Sample()))
    ports = (free_port(), free_port())
    return bare_loops(
        rate_hz,
        ticks,
        sched,
        "bare Zenoh loop",
        [[BARE_ZENOH, str(rate_hz), sched, str(ticks), str(a), str(b), str(size)] for a, b in (ports, ports[::-1])],
    )


def bare_loops(
    rate_hz: float, ticks: int, sched: str, label: str = "bare loop", argvs: list[list[str]] | None = None
) -> list[dict[str, float]]:
    """The floor: two bare Python loops (same timer, no Zenoh, no control law) side by side."""
    import subprocess

    argvs = argvs or [[BARE, str(rate_hz), sched, str(ticks)]] * 2
    procs = [
        subprocess.Popen([sys.executable, "-c", *argv], stdout=subprocess.PIPE, text=True, cwd=ROOT) for argv in argvs
    ]
    rows = []
    for i, p in enumerate(procs):
        out, _ = p.communicate(timeout=ticks / rate_hz + 60)
        misses, cpu, *vals = out.split()
        late = np.array([float(v) for v in vals]) * 1e3
        rows.append(
            {
                "side": f"{label} {i + 1}",
                "rate": rate_hz,
                "ticks": len(late),
                "p50": float(np.percentile(late, 50)),
                "p99": float(np.percentile(late, 99)),
                "max": float(late.max()),
                "misses_per_10k": int(misses) / len(late) * 1e4,
                "comp_p50": float("nan"),
                "comp_p99": float("nan"),
                "achieved": rate_hz,
                "cpu": float(cpu),
            }
        )
    return rows


ONE_TICK = """
import sys, time
from services import kernels_env
from bilateral import kernels
from bilateral.config import SimConfig
from bilateral.simulator import Simulation
from services.loop import LoopTimer, MonotonicClock
kernels_env.apply()
rate, n, compiled = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3] == "compiled"
with kernels.preferred(compiled):  # (the rigs' kernel)
    sim = Simulation(SimConfig())
if compiled:  # each station's tick and door, as TELEOP_KERNELS=compiled makes a live station run them
    for st in (sim.master, sim.slave):
        st.compile(sim.dt)
    for rx in sim.inbound.values():
        rx.door.compile()
for _ in range(400):
    sim.step()
timer = LoopTimer(MonotonicClock(), 1.0 / rate) if rate > 0 else None
busy = 0.0
n = min(n, sim.n - sim.k)  # the ticks the run has left
for _ in range(n):
    if timer is not None:
        timer.wait()
    c = time.thread_time()
    sim.step()
    busy += time.thread_time() - c
    if timer is not None:
        timer.done()
print(busy / n / 2 * 1e6)
"""


def one_tick(quick: bool) -> None:
    """The same station tick in one process (the lock-step simulation: both stations and rigs, no
    Zenoh), its CPU per station and tick back to back and paced by the loop's timer: what sleeping
    between ticks costs the interpreter (its caches are cold at every wake-up); as plain Python and
    with each station's tick, door and rig compiled."""
    import subprocess

    n = 1000 if quick else 3000
    print("## One station tick in one process (no Zenoh, no threads)\n")
    print(
        "| paced at | plain Python: CPU per station tick (µs) | against back to back "
        "| compiled tick, door and rig (µs) | against plain |"
    )
    print("|---|---:|---:|---:|---:|")
    base = math.nan
    modes = ("plain", "compiled") if kernels.available() else ("plain",)
    for rate in (0.0, 1000.0, 200.0):
        label = "back to back" if not rate else f"{rate:g} Hz"
        us = {}
        for mode in modes:
            print(f"measuring one tick, {label}, {mode} ...", file=sys.stderr, flush=True)
            out = subprocess.run(
                [sys.executable, "-c", ONE_TICK, str(rate), str(n), mode], capture_output=True, text=True, check=True
            ).stdout
            us[mode] = float(out.split()[-1])
        base = us["plain"] if not rate else base
        c = us.get("compiled", math.nan)
        print(f"| {label} | {us['plain']:.1f} | {us['plain'] / base:.1f}x | {c:.1f} | {c / us['plain']:.2f}x |")
    print()


@contextlib.contextmanager
def _kernels_env(mode: str) -> Iterator[None]:
    """The stations started within run their kernels as ``TELEOP_KERNELS`` says (unset: ``""``)."""
    old = os.environ.get(kernels.ENV)
    if mode:
        os.environ[kernels.ENV] = mode
    else:
        os.environ.pop(kernels.ENV, None)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(kernels.ENV, None)
        else:
            os.environ[kernels.ENV] = old


def _stops(watch: StallWatch, fn: Callable[..., list[dict[str, float]]], *args: Any) -> list[dict[str, Any]]:
    """``fn(*args)``'s rows, each with the times the machine as a whole stopped meanwhile (a
    wake-up of :mod:`services.testbed.stalls` over :data:`STOP_S` late): a miss then is the
    host's, not the loop's."""
    t0 = time.monotonic()
    rows: list[dict[str, Any]] = list(fn(*args))
    seen = watch.between(t0, time.monotonic())
    for r in rows:
        r["stops"] = f"{len(seen)} (longest {max(late for _, late in seen) * 1e3:.1f} ms)" if seen else "0"
    return rows


#: A wake-up this late [s] of the stall watch counts as the machine stopping (a loop at 1 kHz misses).
STOP_S = 0.002


def main(quick: bool = False) -> int:
    print("# teleop bench loop: master and slave together on this machine\n")
    watch = StallWatch(STOP_S)
    try:
        _main(quick, watch)
    finally:
        watch.close()
    print(
        f"(machine stops: wake-ups of a small SCHED_FIFO 60 process more than {STOP_S * 1e3:g} ms late while "
        "the row's loops ran; a VM's host stops every process at once, and no steal counter shows it)\n"
    )
    one_tick(quick)
    return 0


def _main(quick: bool, watch: StallWatch) -> None:
    print("measuring what one wake-up costs ...", file=sys.stderr, flush=True)
    wake_us, handoff_us = wake_cost(1000 if quick else 3000)
    print(
        f"One wake-up on this machine costs {wake_us:.0f} µs of CPU (a timed 1 ms sleep, with the loop's "
        f"timer slack) and {handoff_us:.0f} µs when one thread wakes another: at 200 Hz each wake-up a tick "
        f"is {wake_us * 200 / 1e4:.2f} % of a core before any work.\n"
    )
    setups = (
        ("normal scheduling", (), ""),
        ("loop thread under SCHED_FIFO 50 (--rt-priority 50)", ("--rt-priority", "50"), ""),
        ("normal scheduling, each station's tick and door compiled (TELEOP_KERNELS=compiled)", (), "compiled"),
    )
    for title, extra, mode in setups:
        if mode and not kernels.available():
            print(f"## {title}\n\nnot measured: numba is not installed (or TELEOP_KERNELS=python)\n")
            continue
        rows = []
        with _kernels_env(mode):
            for rate, secs in ((200.0, 10.0 if quick else 50.0), (1000.0, 4.0 if quick else 10.0)):
                print(f"measuring {rate:g} Hz for {secs:g} s, {title} ...", file=sys.stderr, flush=True)
                sched = "fifo" if extra else "normal"
                rows += _stops(watch, measure, rate, secs, extra)
                rows += _stops(watch, bare_loops, rate, int(rate * secs), sched)
                rows += _stops(watch, bare_zenoh_loops, rate, int(rate * secs), sched)
        print_table(rows, title)
        print(f"### {title}: where each station's CPU went\n")
        print_threads(rows, wake_us)
    print(
        "(bare loop: the same LoopTimer pacing ~10 µs of work, two at once, nothing else: the floor this "
        "machine's scheduler allows; bare Zenoh loop: the same timer, one sample-sized put a tick and the "
        "peer's arrivals taken from a callback's inbox, two Zenoh peers as the stations are: the floor of "
        "a station that talks)\n"
    )


if __name__ == "__main__":
    raise SystemExit(main("--quick" in sys.argv))
