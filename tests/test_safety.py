"""Faults against real processes: stalls of either station, forged samples, floods, bad gains.

Each measures what moves the arm: the slave's (or master's) largest delta P step and reference
step during and after recovery, against the steady-state envelope measured in the same run.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time

import msgpack
import numpy as np
import pytest

from protocol import keys
from protocol.client import ask
from services.testbed.forger import Forger
from services.testbed.rig import TelemetryLog, running_rig, teleop, wait_until
from services.testbed.stalls import StallWatch

pytestmark = [pytest.mark.network]
RAD2DEG = 180.0 / math.pi
COUNT = 2 * math.pi / 4096
GLIDE = math.radians(20.0) * 0.005  # the resume glide's step per 5 ms tick
WINDOW = 3  # ticks


def steps_around(series: dict[str, np.ndarray], t_fault: float, t_resume: float, name: str) -> tuple[float, float]:
    """(largest change over WINDOW ticks in the 3 s before the fault, the same in the 3 s after the resume).

    Over a few ticks, not one: when the two loops' phases are close, one slave tick can see no new
    master sample and the next the newest (a double step at the master's own speed). That is the
    master's motion, not a jump; a jump after a fault shows over any window.
    """
    t = series["mono"][WINDOW:]
    d = np.abs(series[name][WINDOW:] - series[name][:-WINDOW])
    before = d[(t > t_fault - 3.0) & (t < t_fault)].max()
    after = d[(t > t_resume) & (t < t_resume + 3.0)].max()
    return float(before), float(after)


@pytest.mark.parametrize("side", ["slave", "master"])
def test_a_two_second_stall_of_a_station_moves_nothing_faster_than_steady_state(side: str, machine: StallWatch) -> None:
    """SIGSTOP one station for 2 s in free space (the chirp moving), then SIGCONT. Its peer's
    samples pile up meanwhile; the stalled station must see an outage, drop the backlog, and glide
    back: no reference jump, no delta P step beyond the steady envelope + 0.2 bar."""
    with running_rig() as (r, s):
        log = TelemetryLog(s, r.name)
        try:
            for x in ("slave", "master"):
                assert ask(s, r.name, x, "scenario.start", {"name": "free-space"}).ok
            # stopped 3 s into the chirp for 2 s, theta_d moves on by about 12 deg meanwhile
            time.sleep(3.0)
            trips0, t0 = ask(s, r.name, side, "status").data["link_trips"], time.monotonic()
            pid = r.procs[side].pid
            t_stop = time.monotonic()
            os.kill(pid, signal.SIGSTOP)
            time.sleep(2.0)
            os.kill(pid, signal.SIGCONT)
            t_cont = time.monotonic()
            time.sleep(4.0)
            st = ask(s, r.name, side, "status").data
            stops = machine.trips_allowed(t0, f"{side} stall")  # the whole machine's, not the SIGSTOP
            series = log.series(side)
        finally:
            log.close()
    assert trips0 + 1 <= st["link_trips"] <= trips0 + 1 + stops, "the stalled station saw its outage"
    assert st["link"] == "ok"
    dp_before, dp_after = steps_around(series, t_stop, t_cont, "delta_p_bar")
    ref_before, ref_after = steps_around(series, t_stop, t_cont, "ref_rad")
    print(
        f"{side} stall 2 s, largest change over {WINDOW} ticks: delta P {dp_before:.3f} bar before, "
        f"{dp_after:.3f} after; reference "
        f"{ref_before * RAD2DEG:.3f} deg before, {ref_after * RAD2DEG:.3f} after"
    )
    assert dp_after <= dp_before + 0.2, (dp_before, dp_after)
    # the reference moves no faster than the chirp itself did, plus the resume glide and a count
    assert ref_after <= ref_before + WINDOW * GLIDE + COUNT, (ref_before * RAD2DEG, ref_after * RAD2DEG)


def test_a_garbage_flood_in_motion_makes_the_slave_catch_up_at_the_masters_pace() -> None:
    """20,000 garbage messages a second on the slave's sample key for 2 s while the chirp moves. The
    slave's receive path is swamped: live samples are held back, then delivered together. Its
    reference must catch up no faster than the master moves plus the resume speed (before the
    bound it stepped 0.8-0.9 deg in one tick, 180 deg/s), and its valves no harder than before."""
    with running_rig() as (r, s):
        log = TelemetryLog(s, r.name)
        pub = s.declare_publisher(keys.samples(r.name, "m2s"))
        junk = [bytes(np.random.default_rng(k).integers(0, 256, 40, dtype=np.uint8)) for k in range(256)]
        try:
            for x in ("slave", "master"):
                assert ask(s, r.name, x, "scenario.start", {"name": "free-space"}).ok
            time.sleep(4.0)
            t0 = time.monotonic()
            k = 0
            while time.monotonic() < t0 + 2.0:
                for _ in range(20):
                    pub.put(junk[k % 256])
                    k += 1
                time.sleep(0.001)
            t1 = time.monotonic()
            time.sleep(6.5)
            st = ask(s, r.name, "slave", "status").data
            series, master = log.series("slave"), log.series("master")
        finally:
            pub.undeclare()
            log.close()
    assert sum(st["sample_drops"].values()) > 0.5 * k  # the flood reached the slave
    # the chirp's chatter envelope changes along the run (0.22-0.42 bar over 3 ticks in the
    # simulator); steady state is measured on both sides of the fault (3 s before it, and from 3 to
    # 6 s after it), against the flood and the 3 s after it
    tw, d3 = series["mono"][WINDOW:], np.abs(series["delta_p_bar"][WINDOW:] - series["delta_p_bar"][:-WINDOW])
    steady = ((tw > t0 - 3.0) & (tw < t0)) | ((tw > t1 + 3.0) & (tw < t1 + 6.0))
    dp_before, dp_after = float(d3[steady].max()), float(d3[(tw >= t0) & (tw < t1 + 3.0)].max())

    def largest_tick_step(x: dict[str, np.ndarray], name: str) -> float:
        t, d = x["mono"][1:], np.abs(np.diff(x[name]))
        return float(d[(t >= t0) & (t < t1 + 3.0)].max())

    slave_step, master_step = largest_tick_step(series, "ref_rad"), largest_tick_step(master, "theta_enc_rad")
    print(
        f"flood of {k} garbage samples in 2 s: delta P largest change over {WINDOW} ticks {dp_before:.3f} bar "
        f"steady, {dp_after:.3f} during and after; largest reference step in one tick "
        f"{slave_step * RAD2DEG:.3f} deg, the master's own {master_step * RAD2DEG:.3f}; "
        f"catch-up ticks {st['catch_ups']}, link trips {st['link_trips']}"
    )
    assert dp_after <= dp_before + 0.2, (dp_before, dp_after)
    # the master's step stands for its speed x period (to a count); the slave may add the resume
    # speed and a count to catch up, never the whole backlog's motion at once
    assert slave_step <= master_step + COUNT + GLIDE + COUNT, (slave_step * RAD2DEG, master_step * RAD2DEG)


def test_physically_impossible_samples_are_dropped_and_move_nothing() -> None:
    """A rogue peer that reads the live streams and forges on top of them (the live epoch, the
    next sequence, a current stamp): 100 deg, and 900 N m of "contact force" toward the master."""
    with running_rig() as (r, s):
        log = TelemetryLog(s, r.name)
        to_master, to_slave = Forger(s, r.name, "s2m"), Forger(s, r.name, "m2s")
        try:
            time.sleep(1.0)
            for _ in range(200):
                to_master.forge(theta_rad=math.radians(100.0))
                to_master.forge(seq_step=2, tau_hat_nm=900.0)
                to_slave.forge(theta_rad=math.radians(-100.0))
                time.sleep(0.004)
            time.sleep(1.0)
            m, sl = ask(s, r.name, "master", "status").data, ask(s, r.name, "slave", "status").data
            ms = log.series("master")
        finally:
            to_master.close()
            to_slave.close()
            log.close()
    print(
        f"drops: master {m['sample_drops']}, slave {sl['sample_drops']}; largest reflected torque "
        f"{np.nanmax(np.abs(ms['peer_tau_nm'])):.3f} N m"
    )
    dm, ds = m["sample_drops"], sl["sample_drops"]
    # every forgery is refused: for what it is, or (when the real sample of that number got there
    # first) as out of order; being refused, none advanced the sequence, so no real sample was lost
    assert dm.get("implausible_theta", 0) + dm.get("implausible_torque", 0) + dm.get("out_of_order", 0) == 400
    assert ds.get("implausible_theta", 0) + ds.get("out_of_order", 0) == 200
    assert dm.get("implausible_torque", 0) > 0 and ds.get("implausible_theta", 0) > 0
    assert m["link"] == "ok" and sl["link"] == "ok"
    assert np.nanmax(np.abs(ms["peer_tau_nm"])) < 1.0  # the master never reflected the forged force
    assert abs(sl["theta_rad"]) < math.radians(1.0) and abs(m["theta_rad"]) < math.radians(1.0)  # both held home


def test_stop_always_passes_under_a_request_flood() -> None:
    with running_rig() as (r, s):
        for x in ("master", "slave"):
            assert ask(s, r.name, x, "scenario.start", {"name": "free-space"}).ok
        stop_flood = threading.Event()

        def flood() -> None:
            while not stop_flood.is_set():
                for _ in range(20):  # queries without waiting for their replies
                    s.get(
                        keys.control(r.name, "slave"),
                        payload=msgpack.packb(
                            {"t": "rq", "v": 1, "op": "gains.set", "args": {"values": {"rho1": 10.0}}}
                        ),
                        timeout=2.0,
                    )
                time.sleep(0.001)

        workers = [threading.Thread(target=flood) for _ in range(2)]
        for w in workers:
            w.start()
        try:
            time.sleep(0.5)
            replies = [ask(s, r.name, "slave", "scenario.stop", timeout_s=3.0) for _ in range(16)]
        finally:
            stop_flood.set()
            for w in workers:
                w.join()
        status = wait_until(
            lambda: (rep := ask(s, r.name, "slave", "status")).ok and rep.data, 10.0, 0.2, "the flood to drain"
        )
        busy = status["request_drops"].get("busy", 0)
    print(f"16 stops under the flood: {sum(x.ok for x in replies)} ok; {busy} other requests refused as busy")
    assert all(x.ok for x in replies), [x.error for x in replies if not x.ok]
    assert busy > 0  # the flood really was more than the station takes: others were refused


def test_gains_that_destabilise_a_law_are_refused_and_nothing_half_applies() -> None:
    with running_rig() as (r, s):
        proc = teleop("gains", "set", "--side", "slave", "afob.kappa0=1e6", "afob.delta=1e4", *r.tool_args())
        assert proc.returncode == 1 and "adaptation gain 50 per step at 5 ms" in proc.stderr
        assert "nothing changed" in proc.stderr
        assert teleop("gains", "set", "--side", "slave", "afob.m=1e-3", *r.tool_args()).returncode == 1
        proc = teleop("gains", "set", "--side", "slave", "varsigma=1e-300", "afob.delta=20", *r.tool_args())
        assert proc.returncode == 1 and "OverflowError" in proc.stderr and "nothing changed" in proc.stderr
        shown = ask(s, r.name, "slave", "gains.show").data["fields"]
        fields = {f["name"]: f["value"] for f in shown}
        doc = next(f["doc"] for f in shown if f["name"] == "afob.delta")
        assert "stable at 5 ms while period * delta * (1 + eta * a) <= 1" in doc  # the bound, in the schema
        assert fields["afob.delta"] == 10.0 and fields["afob.kappa0"] == 0.1 and fields["varsigma"] == 1e-4
        assert ask(s, r.name, "slave", "status").data["link"] == "ok"


def test_wrong_types_and_disagreements_get_an_answer() -> None:
    with running_rig() as (r, s):
        for args in ({"name": ["free-space"]}, {"name": "contact-soft", "wall": ["soft"]}, {"name": {"a": 1}}):
            rep = ask(s, r.name, "master", "scenario.start", args, timeout_s=2.0)
            assert not rep.ok and ("name" in rep.error or "wall" in rep.error), rep.error
        # a station restarted in manual while its peer runs a scenario: the status says so
        assert ask(s, r.name, "master", "scenario.start", {"name": "contact-soft"}).ok
        out = wait_until(
            lambda: (p := teleop("status", *r.tool_args())).returncode == 0 and "disagree" in p.stdout and p.stdout,
            5.0,
            0.3,
            "the disagreement",
        )
        assert "warning: the stations disagree on the scenario: master 'contact-soft', slave 'manual'" in out


@pytest.mark.root
def test_a_three_second_partition_ends_without_a_jump() -> None:
    """veth down for 3 s between the stations' namespaces, then up: TCP delivers its backlog at once;
    the slave drops it (stale by the sender's clock) and glides back."""
    from services.testbed.netns import why_not

    reason = why_not()
    if reason is not None:
        pytest.skip(f"network namespaces: {reason}")
    from services.testbed.fault_probe import partition

    out = partition(3.0)
    print(f"partition 3 s: {out}")
    # noticed while the partition lasted (how soon, ~the 0.1 s link timeout, is `teleop bench faults`'
    # figure: a loaded machine delays the probe's own reading, so it is printed, not asserted)
    assert out["detect_s"] is not None and out["detect_s"] < 3.0
    assert out["relink_s"] is not None and out["relink_s"] < 5.0
    assert out["dp_step_after_bar"] <= out["dp_step_before_bar"] + 0.2
    assert out["ref_step_after_deg"] <= out["ref_step_before_deg"] + 0.1 + 0.088  # the glide's 20 deg/s, a count
