"""Real station processes over real Zenoh on loopback (scouting off, explicit ports).

These take real time (the stations run at 200 Hz); each test says what it measures and the
tolerance it allows. No test asserts how fast anything is: loop timing lives in `teleop bench loop`.
"""

from __future__ import annotations

import json
import math
import time

import msgpack
import numpy as np
import pytest
import zenoh

from bilateral import metrics
from bilateral.config import SimConfig
from bilateral.sample import Sample, values
from bilateral.simulator import simulate
from protocol import keys
from protocol.client import ask
from protocol.messages import SCHEMA_VERSION, ControlSample, Request
from services.testbed.rig import TelemetryLog, running_rig, teleop, wait_until
from services.testbed.stalls import StallWatch

pytestmark = [pytest.mark.network]

RAD2DEG = 180.0 / math.pi


@pytest.fixture(scope="module")
def rig():  # type: ignore[no-untyped-def]
    """One running master+slave pair shared by the tests that do not kill a station."""
    with running_rig() as pair:
        yield pair


def test_free_space_over_the_network_matches_the_simulator(rig) -> None:  # type: ignore[no-untyped-def]
    r, s = rig
    log = TelemetryLog(s, r.name)
    try:
        for side in ("slave", "master"):
            assert ask(s, r.name, side, "scenario.start", {"name": "free-space"}).ok
        time.sleep(10.6)
        m, sl = log.series("master"), log.series("slave")
    finally:
        log.close()
        for side in ("master", "slave"):
            ask(s, r.name, side, "scenario.stop")
    assert m and sl, "telemetry flowed from both stations"
    i0 = int(np.argmax(np.abs(m["theta_d_rad"]) > 0))  # first tick of the chirp
    t0 = m["mono"][i0] - 0.005
    sel = (m["mono"] >= t0) & (m["mono"] < t0 + 10.0)
    tm, th_m, th_d = m["mono"][sel], m["theta_rad"][sel], m["theta_d_rad"][sel]
    th_s = metrics.on_grid(tm, sl["mono"], sl["theta_rad"])  # same host: one monotonic clock
    net = {k: v for k, v in metrics.tracking(th_d, th_m, th_s).items() if k.startswith("l2_")}
    net = {"ms": net["l2_ms_deg"], "ds": net["l2_ds_deg"], "dm": net["l2_dm_deg"]}
    # The stations' real latency is the Zenoh transport (~0.2 ms here) plus the phase between the
    # two loops (0 to one period, set by when each started): the slave acts on the master's angle
    # somewhere between the same tick and one tick later. So the networked errors lie between the
    # simulator's ideal rig (transport 0) and the simulator with one tick of transport.
    cfg = SimConfig(scenario="free-space", duration_s=10.0)
    ideal = simulate(cfg).metrics
    one_tick = simulate(cfg.replace(link={"transport_s": cfg.dt_s})).metrics
    # Measured on the development machine: ms 0.315 (band 0.316-0.371), ds 0.369 (0.367-0.421),
    # dm 0.090 (0.086). Allowed: the band widened by 10 % or 0.02 deg for scheduling jitter; the
    # master's own error dm does not involve the network at all, only its loop's timing, and gets
    # 0.06 deg of scheduling noise around the simulator's.
    print(
        f"network L2 ms {net['ms']:.3f} ds {net['ds']:.3f} dm {net['dm']:.3f} deg; simulator ideal "
        f"{ideal['l2_ms_deg']:.3f}/{ideal['l2_ds_deg']:.3f}, one tick {one_tick['l2_ms_deg']:.3f}/"
        f"{one_tick['l2_ds_deg']:.3f}"
    )
    # Above, 15 %: at load 8 on 2 cores (Zenoh's threads at normal priority beside the FIFO loops) ms
    # measured 0.405-0.411 against the one-tick 0.371 (+9-11 %); one more tick of latency (0.446) still fails.
    for k, floor in (("ms", 0.02), ("ds", 0.02)):
        lo, hi = ideal[f"l2_{k}_deg"], one_tick[f"l2_{k}_deg"]
        assert lo - max(0.1 * lo, floor) <= net[k] <= hi + max(0.15 * hi, floor), (k, net, ideal, one_tick)
    assert abs(net["dm"] - ideal["l2_dm_deg"]) <= 0.06, (net, ideal)
    assert np.isfinite(m["peer_theta_rad"][sel]).all() and np.isfinite(sl["peer_theta_rad"]).any()  # both ways


def test_delay_raises_rtt_by_twice_the_delay_within_a_second(rig, machine: StallWatch) -> None:  # type: ignore[no-untyped-def]
    r, s = rig
    t0 = time.monotonic()
    base = wait_until(lambda: ask(s, r.name, "master", "status").data.get("rtt_s"), 5.0, what="an RTT")
    # the trips before it (the module's rig ran other tests first): a whole machine stopped for the
    # link's margin (a VM's host, services/testbed/stalls.py) trips the link wherever it happens
    trips0 = {side: ask(s, r.name, side, "status").data["link_trips"] for side in keys.SIDES}
    proc = teleop("delay", "set", "--m2s", "100ms", "--s2m", "100ms", *r.tool_args())
    t_set = time.monotonic()
    assert proc.returncode == 0, proc.stderr
    assert "m2s 100 ms, s2m 100 ms" in proc.stdout
    try:
        rtt = wait_until(
            lambda: (v := ask(s, r.name, "master", "status").data.get("rtt_s")) and v > base + 0.150 and v,
            5.0,
            0.02,
            "RTT to rise",
        )
        # how soon it showed is a figure, not a verdict (a loaded machine delays it): printed
        print(f"delay set -> RTT up by {(rtt - base) * 1e3:.1f} ms after {time.monotonic() - t_set:.2f} s")
        # 2 x 100 ms added; allowed +-10 ms (tick quantisation at 5 ms on each side)
        assert rtt - base == pytest.approx(0.200, abs=0.010)
        shown = json.loads(teleop("delay", "show", "--json", *r.tool_args()).stdout)
        assert shown["master"]["m2s_s"] == 0.1 and shown["slave"]["s2m_s"] == 0.1
        for side in keys.SIDES:  # raising the delay is not a link loss, either way
            st = ask(s, r.name, side, "status").data
            stops = machine.trips_allowed(t0, side)
            assert st["link"] == "ok" and st["link_trips"] - trips0[side] <= stops, (side, trips0, st, stops)
    finally:
        assert teleop("delay", "set", "--m2s", "0ms", "--s2m", "0ms", *r.tool_args()).returncode == 0


def test_loss_drops_about_the_requested_fraction(rig) -> None:  # type: ignore[no-untyped-def]
    r, s = rig
    before = ask(s, r.name, "slave", "status").data
    assert teleop("delay", "set", "--loss", "10%", *r.tool_args()).returncode == 0
    time.sleep(3.0)
    assert teleop("delay", "set", "--loss", "0", *r.tool_args()).returncode == 0
    after = ask(s, r.name, "slave", "status").data
    lost = after["samples_lost_emulated"] - before["samples_lost_emulated"]
    seen = after["samples_received"] - before["samples_received"]
    assert seen > 400
    # binomial: with ~600 samples the 3-sigma band around 10 % is about +-3.7 %
    assert lost / seen == pytest.approx(0.10, abs=0.04)


def test_invalid_gain_and_delay_requests_are_rejected_naming_the_field(rig) -> None:  # type: ignore[no-untyped-def]
    r, s = rig
    proc = teleop("gains", "set", "--side", "slave", "alpha=1.5", *r.tool_args())
    assert proc.returncode == 1 and "alpha" in proc.stderr and "(0.5, 1)" in proc.stderr
    assert "nothing changed" in proc.stderr
    proc = teleop("gains", "set", "--side", "slave", "lambda=-2", "rho1=12", *r.tool_args())
    assert proc.returncode == 1 and "lambda" in proc.stderr
    proc = teleop("delay", "set", "--m2s", "-5ms", *r.tool_args())  # the CLI's own check, in ms
    assert proc.returncode == 2 and "m2s: -5ms is negative" in proc.stderr
    proc = teleop("delay", "set", "--loss", "150%", *r.tool_args())
    assert proc.returncode == 2 and "loss: 150% is more than 100%" in proc.stderr
    # the station checks again, and answers in the units of the request (s, and a fraction for loss)
    rep = ask(s, r.name, "master", "delay.set", {"m2s_s": 20.0})
    assert not rep.ok and rep.error == "m2s_s: 20 s is out of range (allowed 0 to 10 s); nothing changed"
    rep = ask(s, r.name, "slave", "delay.set", {"loss": 1.5})
    assert not rep.ok and rep.error == "loss: 1.5 is out of range (allowed 0 to 1); nothing changed"
    rep = ask(s, r.name, "slave", "gains.set", {"values": {"j_d": 0.02}})
    assert not rep.ok and "j_d" in rep.error and "master" in rep.error
    # nothing changed: the half-valid request above (lambda bad, rho1 good) left rho1 alone
    fields = {f["name"]: f["value"] for f in ask(s, r.name, "slave", "gains.show").data["fields"]}
    assert fields["rho1"] == 10.0 and fields["lambda"] == 8.0 and fields["alpha"] == pytest.approx(5 / 7)
    assert ask(s, r.name, "master", "delay.show").data["m2s_s"] == 0.0
    # and a valid one is applied and reported
    proc = teleop("gains", "set", "--side", "slave", "lambda=7.5", "rho1=11", *r.tool_args())
    assert proc.returncode == 0 and "lambda=7.5" in proc.stdout
    fields = {f["name"]: f["value"] for f in ask(s, r.name, "slave", "gains.show").data["fields"]}
    assert fields["lambda"] == 7.5 and fields["rho1"] == 11.0
    # the configuration it reports (the header every recorder writes) is the one it runs: it said 8 here
    shown = ask(s, r.name, "slave", "config.show").data
    assert shown["config"]["slave"]["gains"]["fntsmc"]["lambda"] == 7.5 and shown["dt_s"] == shown["config"]["dt_s"]
    assert teleop("gains", "set", "--side", "slave", "lambda=8", "rho1=10", *r.tool_args()).returncode == 0


def test_selecting_the_rtob_to_drive_fntsmc_warns_in_the_reply(rig) -> None:  # type: ignore[no-untyped-def]
    r, s = rig
    proc = teleop("gains", "set", "--side", "slave", "--observer", "rtob", *r.tool_args())
    try:
        assert proc.returncode == 0, proc.stderr
        warn = [ln for ln in proc.stderr.splitlines() if "warning" in ln]
        assert len(warn) == 1 and warn[0].startswith("slave: warning: the RTOB") and "unstable" in warn[0]
        # warned, not refused (the status snapshot refreshes at 10 Hz)
        wait_until(lambda: ask(s, r.name, "slave", "status").data["observer"] == "rtob", 2.0, 0.1, "rtob selected")
    finally:
        assert teleop("gains", "set", "--side", "slave", "--observer", "afob", *r.tool_args()).returncode == 0
    wait_until(lambda: ask(s, r.name, "slave", "status").data["observer"] == "afob", 2.0, 0.1, "afob back")


def test_a_rig_with_no_station_says_so_at_once(rig) -> None:  # type: ignore[no-untyped-def]
    _, s = rig
    rep = ask(s, "nobody-here", "master", "status", timeout_s=2.0)  # a read goes to the read-only key
    assert not rep.ok and "no station answers on teleop/nobody-here/info/master" in rep.error
    assert "--rig nobody-here" in rep.error
    rep = ask(s, "nobody-here", "master", "safe", timeout_s=2.0)  # a change to the control key
    assert not rep.ok and "no station answers on teleop/nobody-here/ctl/master" in rep.error


TAIL = list(values(Sample()))[7:]  # the fields after echo_hold_s, at their defaults


def hostile_payloads() -> list[bytes]:
    rng = np.random.default_rng(1)
    good = ControlSample.encode(Sample(5, 1.0, 0.1, 0.0, 0.0, -1, 0.0))
    out = [bytes(rng.integers(0, 256, n, dtype=np.uint8)) for n in (0, 1, 7, 60, 300)]
    out += [good[:-3], good[:5], good + b"\x00" * 600]  # truncated, oversized
    out.append(msgpack.packb(["cs", SCHEMA_VERSION + 1, 5, 1.0, 0.1, 0.0, 0.0, -1, 0.0, *TAIL]))  # wrong version
    out.append(msgpack.packb(["xx", SCHEMA_VERSION, 5, 1.0, 0.1, 0.0, 0.0, -1, 0.0, *TAIL]))  # wrong tag
    out.append(msgpack.packb(["cs", SCHEMA_VERSION, 5, 1.0, float("nan"), 0.0, 0.0, -1, 0.0, *TAIL]))
    out.append(msgpack.packb(["cs", SCHEMA_VERSION, 5, 1.0, 0.1, float("inf"), 0.0, -1, 0.0, *TAIL]))
    out.append(msgpack.packb(["cs", SCHEMA_VERSION, 5, 1.0, 50.0, 0.0, 0.0, -1, 0.0, *TAIL]))  # 50 rad: out of range
    out.append(msgpack.packb(["cs", SCHEMA_VERSION, -4, 1.0, 0.1, 0.0, 0.0, -1, 0.0, *TAIL]))  # negative seq
    out.append(msgpack.packb(["cs", SCHEMA_VERSION, 5, 1.0, "0.1", 0.0, 0.0, -1, 0.0, *TAIL]))  # wrong type
    out.append(msgpack.packb({"t": "cs"}))
    return out


def test_hostile_input_is_dropped_and_counted_and_changes_nothing(rig, machine: StallWatch) -> None:  # type: ignore[no-untyped-def]
    r, s = rig
    t0 = time.monotonic()
    before = {side: ask(s, r.name, side, "status").data for side in ("master", "slave")}
    gains_before = ask(s, r.name, "slave", "gains.show").data
    # BLOCK: every hostile message is delivered (not shed by Zenoh), so the counts below are exact
    pubs = [
        s.declare_publisher(keys.samples(r.name, d), congestion_control=zenoh.CongestionControl.BLOCK)
        for d in ("m2s", "s2m")
    ]
    try:
        payloads = hostile_payloads()
        for p in payloads:
            for pub in pubs:
                pub.put(p)
        rng = np.random.default_rng(2)
        for i in range(10_000):  # a flood: random garbage on both sample keys
            pubs[i % 2].put(bytes(rng.integers(0, 256, 1 + i % 80, dtype=np.uint8)))
        # hostile control requests
        bad_requests = [
            b"",
            b"\xff\xfe",
            msgpack.packb({"t": "rq", "v": 99, "op": "status"}),
            msgpack.packb({"t": "rq", "v": SCHEMA_VERSION, "op": "format-disk"}),
            msgpack.packb(
                {"t": "rq", "v": SCHEMA_VERSION, "op": "gains.set", "args": {"values": {"lambda": float("nan")}}}
            ),
            msgpack.packb({"t": "rq", "v": SCHEMA_VERSION, "op": "gains.set", "args": {"values": {"lambda": 1e9}}}),
            Request("delay.set", {"m2s_s": "fast"}).encode(),
            b"\x00" * 70_000,
        ]
        for payload in bad_requests:
            for rep in s.get(keys.control(r.name, "slave"), payload=payload, timeout=3.0):
                assert rep.ok is not None  # answered, with an error reply
        time.sleep(1.5)
    finally:
        for pub in pubs:
            pub.undeclare()
    after = {side: ask(s, r.name, side, "status").data for side in ("master", "slave")}
    for side in ("master", "slave"):
        b, a = before[side], after[side]
        drops = sum(a["sample_drops"].values()) - sum(b["sample_drops"].values())
        assert drops >= 5000, (side, a["sample_drops"])  # each side got half the flood (and dropped it)
        for reason in ("undecodable", "wrong_version", "non_finite", "out_of_range", "oversized", "bad_type"):
            assert a["sample_drops"].get(reason, 0) > 0, (side, reason, a["sample_drops"])
        stops = machine.trips_allowed(t0, side)
        assert a["link"] == "ok" and a["link_trips"] - b["link_trips"] <= stops, (side, a["link_trips"], stops)
        assert a["ticks"] > b["ticks"] + 100  # the loop kept ticking through it all (figures refresh at 1 Hz)
        assert a["rate_hz"] > 150.0  # loose functional bound (target 200 Hz); timing is benchmarked
    assert sum(after["slave"]["request_drops"].values()) >= len(bad_requests) - 1
    assert ask(s, r.name, "slave", "gains.show").data == gains_before


def test_stations_running_their_tick_compiled_link_arm_and_track_as_the_plain_ones(
    monkeypatch, machine: StallWatch
) -> None:  # type: ignore[no-untyped-def]
    """``TELEOP_KERNELS=compiled``: each station runs its tick and door as one compiled call (compiled
    at start; the first start of a version takes tens of seconds, so the link gets minutes). Both say
    so in their status, link, arm, and track the free-space chirp in the band the plain stations do.
    The slave runs with ``--spin-us 0`` (no busy-wait before its deadlines) and says so too."""
    from bilateral import kernels
    from services.testbed.probe import collect
    from services.testbed.rig import Rig, wait_linked

    if not kernels.available():
        pytest.skip("numba is not installed (or TELEOP_KERNELS=python): nothing compiles")
    monkeypatch.setenv(kernels.ENV, "compiled")
    rig = Rig()
    rig.start("master")
    rig.start("slave", "--spin-us", "0")  # and the slave sleeps to each deadline without busy-waiting
    session = rig.session()
    try:
        wait_linked(session, rig.name, online_s=300.0, link_s=60.0)
        t0 = time.monotonic()
        out = collect(session, rig.name, 5.0)
        stops = machine.trips_allowed(t0, "compiled stations")
    finally:
        session.close()
        rig.stop_all()
    for side in ("master", "slave"):
        st, win = out["status"][side], out["window"][side]
        assert st["kernels"] == "compiled", (side, st["kernels"])
        assert st["link"] == "ok" and out["link_trips"][side] <= stops, (side, st, stops)
        assert sum(win["sample_drops"].values()) <= 0.01 * win["samples_received"], (side, win)
    assert out["status"]["slave"]["spin_us"] == 0.0 and out["status"]["master"]["spin_us"] > 0.0
    # the band of the multi-host probe (the simulator's 0.32-0.37 / 0.37-0.42 deg, widened for the
    # probe's window and scheduling noise)
    print(f"compiled stations: L2 ms {out['l2_ms_deg']:.3f} ds {out['l2_ds_deg']:.3f} deg")
    assert 0.22 < out["l2_ms_deg"] < 0.52 and 0.27 < out["l2_ds_deg"] < 0.57
