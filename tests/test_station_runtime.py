"""The station runtime's own state: the mailbox between the control thread and the loop, the
running configuration, the recorded period, a station that answers only once it has ticked, and a
process's CPU told thread by thread (what `teleop bench loop` reads of each station)."""

from __future__ import annotations

import threading
import time

import pytest

from bilateral.config import SimConfig
from bilateral.params import as_dict
from services.requests import SetLink
from services.station import Mailbox
from services.testbed.rig import Rig, wait_until


def _loop(box: Mailbox, take_after_s: float, apply_s: float, applied: list[object]) -> threading.Thread:
    """A loop that takes the waiting change after ``take_after_s`` and spends ``apply_s`` applying it."""

    def run() -> None:
        time.sleep(take_after_s)
        letter = box.take()
        if letter is not None:

            def slow(change: object, now: float) -> dict[str, object]:
                time.sleep(apply_s)
                applied.append(change)
                return {"applied": True}

            letter.deliver(slow, 0.0)  # type: ignore[arg-type]

    th = threading.Thread(target=run)
    th.start()
    return th


def test_a_change_the_loop_took_at_the_timeout_is_reported_applied_not_withdrawn() -> None:
    """The old runtime replied "nothing applied" and the loop applied it anyway."""
    box, applied = Mailbox(), []
    change = SetLink(SimConfig().link)
    th = _loop(box, take_after_s=0.18, apply_s=0.3, applied=applied)
    reply = box.post(change, timeout=0.2)  # the loop takes it just before the timeout, and is slow
    th.join()
    assert applied == [change] and reply.ok and reply.data == {"applied": True}


def test_a_change_the_loop_never_took_is_withdrawn_and_never_applied() -> None:
    box, applied = Mailbox(), []
    th = _loop(box, take_after_s=0.3, apply_s=0.0, applied=applied)
    reply = box.post(SetLink(SimConfig().link), timeout=0.1)
    th.join()
    assert not reply.ok and "nothing applied" in reply.error and applied == []
    assert box.take() is None


def test_a_recording_s_period_is_its_header_s() -> None:
    """A 1 kHz station's recording (header dt_s 0.001) replayed and reported at 5 ms before."""
    from services.recording import config_of

    head = {
        "software_version": "x",
        "host": "h",
        "sides": ["slave"],
        "mode": "station",
        "dt_s": 0.001,
        "config": as_dict(SimConfig()),
    }
    assert config_of({"/config": [head]}).dt_s == 0.001


@pytest.mark.network
def test_a_station_is_seen_only_once_it_has_ticked_and_its_status_then_has_every_key() -> None:
    from protocol.client import ask, online
    from protocol.status import KEYS

    rig = Rig()
    rig.start("slave")
    s = rig.session()
    try:
        wait_until(lambda: "slave" in online(s, rig.name, timeout_s=0.2), 30.0, 0.01, "the slave's liveliness")
        st = ask(s, rig.name, "slave", "status").data  # the first query once it appears
        assert set(KEYS) - {"error", "disagreements", "replay"} <= set(st), set(KEYS) - set(st)
        assert st["online"] is True and st["scenario"] == "manual" and st["rate_target_hz"] == 200.0
    finally:
        s.close()
        rig.stop_all()


@pytest.mark.network
def test_only_the_loop_thread_runs_under_sched_fifo() -> None:
    """--rt-priority puts the loop thread, and no other, under SCHED_FIFO: a library's worker threads
    (scipy's OpenBLAS, imported at a filter's first discretisation) or Zenoh's callback threads
    created by the loop would inherit it; two stations' spinning BLAS workers at FIFO 50 once
    starved a 2-core machine for good."""
    import os

    if os.geteuid() != 0:
        pytest.skip("SCHED_FIFO needs root (or CAP_SYS_NICE): not measured here")
    from protocol.client import online

    rig = Rig()
    rig.start("master", "--rt-priority", "50")
    s = rig.session()
    try:
        wait_until(lambda: "master" in online(s, rig.name, timeout_s=0.2), 30.0, 0.05, "the master's liveliness")
        pid = rig.procs["master"].pid
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
        fifo = [t for t in tids if os.sched_getscheduler(t) == os.SCHED_FIFO]
        print(f"{len(fifo)} of {len(tids)} threads under SCHED_FIFO")
        assert fifo == [pid], (fifo, pid)  # the loop runs in the main thread
    finally:
        s.close()
        rig.stop_all()


@pytest.mark.network
def test_presence_is_pushed_as_stations_come_and_go() -> None:
    """The dashboard's online set (protocol.client.Presence): a station that starts appears, one that
    stops disappears, without a query (a loaded machine once made a live station look offline when
    the liveliness reply took longer than the dashboard's 0.3 s timeout)."""
    from protocol.client import Presence

    rig = Rig()
    s = rig.session()
    presence = Presence(s, rig.name)
    try:
        assert presence.sides() == set()
        rig.start("slave")
        wait_until(lambda: presence.sides() == {"slave"}, 30.0, 0.05, "the slave to appear")
        rig.procs["slave"].terminate()
        rig.procs["slave"].wait(timeout=15)
        wait_until(lambda: presence.sides() == set(), 30.0, 0.05, "the slave to disappear")
    finally:
        presence.close()
        s.close()
        rig.stop_all()


@pytest.mark.network
def test_a_station_says_whom_it_waits_for_when_it_links_and_when_it_stops() -> None:
    """Old code: a slave without a master printed its start line only."""
    from protocol.client import ask

    rig = Rig()
    s = rig.session()
    try:
        slave = rig.start("slave")
        rig.start("master")
        wait_until(lambda: ask(s, rig.name, "slave", "status").data.get("link") == "ok", 30.0, 0.1, "the slave linked")
        slave.terminate()
        _, err = slave.communicate(timeout=15)
    finally:
        s.close()
        rig.stop_all()
    lines = err.splitlines()
    print("\n".join(lines))
    assert any("waiting for the master (connecting to " + rig.endpoint("master") in x for x in lines), err
    assert any("linked to the master: its samples arrive fresh" in x for x in lines), err
    assert lines[-1].endswith("teleop slave: stopped"), err


_BURNER = """
import sys, threading, time
ready, go, burnt, stop = (threading.Event() for _ in range(4))
def burn():
    with open(f"/proc/self/task/{threading.get_native_id()}/comm", "w") as f:
        f.write("tx-0")  # named as one of Zenoh's runtime threads
    ready.set()
    go.wait()
    c = time.thread_time()
    while time.thread_time() - c < 0.3:
        pass
    burnt.set()
    stop.wait()
t = threading.Thread(target=burn, daemon=True)
t.start()
ready.wait()
print("ready", flush=True)
sys.stdin.readline()
go.set()
burnt.wait()  # (not while it burns: waiting for the interpreter lock would be wake-ups too)
for _ in range(50):
    time.sleep(0.002)
print("done", flush=True)
sys.stdin.readline()
"""


def test_a_processes_cpu_is_told_thread_by_thread_with_its_wake_ups() -> None:
    """`teleop bench loop` splits each station's CPU by thread (the loop, Zenoh's runtime, the rest)
    with their wake-ups, from the scheduler's own counts. A child whose thread named as Zenoh's
    burns 0.3 s of CPU and whose main thread then sleeps 50 times shows exactly that between two readings."""
    import subprocess
    import sys

    from services.testbed.rig import thread_cpu, thread_split

    child = subprocess.Popen([sys.executable, "-c", _BURNER], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdin is not None
        assert child.stdout.readline().strip() == "ready"
        before = thread_cpu(child.pid)
        assert "tx-0" in {name for name, _, _ in before.values()}
        child.stdin.write("\n")
        child.stdin.flush()
        assert child.stdout.readline().strip() == "done"
        split = thread_split(child.pid, before, thread_cpu(child.pid), 1.0)  # per second: CPU s x 100
        zenoh_cpu, _ = split["zenoh"]
        loop_cpu, loop_wakes = split["loop"]
        assert zenoh_cpu >= 30.0 * 0.99, split  # the 0.3 s it burnt (the scheduler's count, as thread_time's)
        assert loop_cpu < 10.0, split  # 50 sleeps cost the main thread milliseconds, not the burner's 0.3 s
        assert 50 <= loop_wakes <= 60, split  # each sleep is one wake-up (and a wait or two around them)
        assert split["other"] == (0.0, 0.0), split  # no other thread ran
        child.stdin.write("\n")
        child.stdin.flush()
        assert child.wait(timeout=10) == 0
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
