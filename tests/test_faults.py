"""Faults with real processes: a station killed and restarted, and the demo's start and stop.

Kept apart from test_network.py so no other station pair runs while these measure.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
import uuid

import numpy as np
import pytest

from protocol.client import ask
from services.testbed.rig import ROOT, TelemetryLog, arm_linked, free_port, running_rig, teleop, wait_until
from services.testbed.stalls import StallWatch

pytestmark = [pytest.mark.network]

RAD2DEG = 180.0 / math.pi


def test_sigkill_of_the_slave_trips_the_master_and_a_restart_resumes_smoothly(machine: StallWatch) -> None:
    t0 = time.monotonic()
    with running_rig() as (r, s):
        log = TelemetryLog(s, r.name)
        try:
            for side in ("master", "slave"):
                assert ask(s, r.name, side, "scenario.start", {"name": "manual"}).ok
            assert ask(s, r.name, "master", "hand", {"angle_deg": 8.0}).ok  # the operator holds the stick at 8 deg
            time.sleep(2.5)
            t_kill = time.monotonic()
            os.kill(r.procs["slave"].pid, signal.SIGKILL)
            r.procs.pop("slave").wait()
            st = wait_until(
                lambda: (d := ask(s, r.name, "master", "status").data).get("link") == "lost" and d,
                5.0,
                0.02,
                "master watchdog",
            )
            stops = machine.trips_allowed(t0, "slave killed")  # the whole machine's, beside the kill
            assert 1 <= st["link_trips"] <= 1 + stops, (st["link_trips"], stops)
            time.sleep(0.5)
            t_restart = time.monotonic()
            r.start("slave")
            wait_until(lambda: ask(s, r.name, "slave", "status").data.get("link") == "ok", 30.0, 0.1, "restarted slave")
            wait_until(lambda: ask(s, r.name, "master", "status").data.get("link") == "ok", 5.0, 0.05, "master link")
            # a restarted slave starts disarmed, and its samples disarm the master: re-arming is explicit
            wait_until(
                lambda: ask(s, r.name, "master", "status").data.get("arming_why") == "the slave is disarmed",
                5.0,
                0.05,
                "the master disarmed by the new slave",
            )
            armed, line = arm_linked(s, r.name)
            assert armed, line
            time.sleep(2.5)
            m, sl = log.series("master"), log.series("slave")
        finally:
            log.close()
    # the watchdog tripped within the link timeout (100 ms beyond the 0 ms delay), allowing
    # 30 ms for the last sample in flight and two ticks of scheduling
    after = m["mono"] > t_kill
    t_trip = m["mono"][after & (m["link_ok"] == 0)][0]
    assert t_trip - t_kill <= 0.100 + 0.030, t_trip - t_kill
    assert m["link_ok"][-1] == 1.0 and np.isfinite(m["rtt_s"][-10:]).all()  # picked up again, RTT measured
    # No jump in commanded pressure. The master's delta P chatters by up to ~0.2 bar per tick in
    # steady state (the eps sign(s) term on quantised velocity). In the second after the kill and
    # in the 2 s after the new slave comes up, its steps stay within the envelope of the 2.4 s
    # before the kill + 0.1 bar (a bump would be of the order of the 0.35 bar it holds). The new
    # slave glides onto the master's angle (20 deg/s): its steps stay below 0.5 bar, where jumping
    # onto the master's 4 deg would take more than 1 bar.
    t = m["mono"][1:]
    steps = np.abs(np.diff(m["delta_p_bar"]))
    envelope = steps[(t > t_kill - 2.4) & (t < t_kill)].max()
    after_kill = steps[(t > t_kill) & (t < t_kill + 1.0)].max()
    after_restart = steps[(t > t_restart) & (t < t_restart + 2.0)].max()
    assert after_kill <= envelope + 0.1 and after_restart <= envelope + 0.1, (envelope, after_kill, after_restart)
    new = sl["mono"][1:] > t_kill
    assert np.abs(np.diff(sl["delta_p_bar"]))[new].max() < 0.5
    # and ends up tracking the master again (within 0.5 deg)
    assert abs(sl["theta_rad"][-1] - m["theta_rad"][-1]) * RAD2DEG < 0.5
    assert abs(m["theta_rad"][-1]) * RAD2DEG > 2.0  # the master really was away from home


def test_demo_tours_on_its_own_ports_and_stops_cleanly() -> None:
    """The demo opens on something alive (the tour's free space), on ports it is given."""
    mp, sp, rig = free_port(), free_port(), "demo-" + uuid.uuid4().hex[:6]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.cli",
            "demo",
            "--no-dashboard",
            "--rig",
            rig,
            "--master-port",
            str(mp),
            "--slave-port",
            str(sp),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    tools = ["--rig", rig, "--connect", f"tcp/127.0.0.1:{mp}", "--connect", f"tcp/127.0.0.1:{sp}"]
    try:
        line = proc.stdout.readline()  # type: ignore[union-attr]
        assert "master (pid" in line and "slave (pid" in line and f"127.0.0.1:{mp}" in line
        pids = [int(x.split(")")[0]) for x in line.split("pid ")[1:]]
        printed = "".join(proc.stdout.readline() for _ in range(4))  # type: ignore[union-attr]
        assert "tour" in printed and f"teleop scenario start contact-stiff --rig {rig}" in printed
        st = wait_until(
            lambda: (
                (d := json.loads(teleop("status", "--json", *tools).stdout))
                and d["master"]["scenario"] == d["slave"].get("scenario") == "free-space"
                and d
            ),
            30.0,
            0.5,
            "the tour's free space on both stations",
        )  # the tour asks one, then the other
        assert st["master"]["online"] and st["slave"]["online"] and st["slave"]["scenario"] == "free-space"
        assert st["master"]["scenario_remaining_s"] > 20.0  # 30 s scenario, just started
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=15) == 0
        # it arms once both links are ok (old code asked at once, one station refused, and the
        # stations' first lines told a new user the other "refused to arm")
        err = proc.stderr.read()  # type: ignore[union-attr]
        assert "teleop master: armed" in err and "refused to arm" not in err, err[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
    for pid in pids:  # nothing left behind
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_demo_names_the_busy_port_and_what_to_do() -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "services.cli",
                "demo",
                "--no-dashboard",
                "--rig",
                "busy-test",
                "--master-port",
                str(port),
                "--slave-port",
                str(free_port()),
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=30,
        )
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert f"port {port} (master station) is already in use" in line
    assert "teleop demo --master-port" in line  # what to do, with free ports filled in


def test_the_tour_judges_a_scenario_that_ran_out_by_its_own_clock_too() -> None:
    """Under load the tour stopped itself ~55 s in with "manual was started by hand": its last poll
    had seen 1.6 s left, and only a last-seen remaining time under 1 s counted as the scenario's end."""
    from services.demo import ended_by_itself

    assert ended_by_itself("manual", 1.6, 30.3, 30.0)  # a poll missed at the end: still its own end
    assert ended_by_itself("manual", 0.2, 29.0, 30.0)
    assert not ended_by_itself("manual", 18.0, 12.0, 30.0)  # stopped by hand mid-run
    assert not ended_by_itself("contact-stiff", 0.1, 30.5, 30.0)  # another scenario: started by hand
