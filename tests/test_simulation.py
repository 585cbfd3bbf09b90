"""Closed-loop runs of the lock-step simulator: ordering, stability, determinism, delay, watchdog."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import run

from bilateral.config import SimConfig
from bilateral.link import DelayLine, SimClock
from bilateral.params import with_values
from bilateral.simulator import Simulation, simulate


def test_free_space_pid_error_exceeds_fntsmc() -> None:
    pid, fnt = run("free-space", "pid").metrics, run("free-space", "fntsmc").metrics
    for idx in ("l2_ms_deg", "emax_ms_deg", "l2_ds_deg", "emax_ds_deg"):
        assert pid[idx] > 1.5 * fnt[idx], idx


def test_free_space_master_tracks_its_chirp() -> None:
    m = run("free-space", "fntsmc").metrics
    assert m["l2_dm_deg"] < 0.5  # the chirp's amplitude is 12.6 deg
    assert m["contact_episodes"] == 0


@pytest.mark.parametrize("scenario,start,end", [("contact-soft", 12.0, 18.0), ("contact-stiff", 13.0, 19.0)])
def test_contact_runs_are_stable_with_one_episode(scenario: str, start: float, end: float) -> None:
    r = run(scenario)
    m, ms, sl, t = r.metrics, r.master, r.slave, r.t
    assert m["contact_episodes"] == 1
    ((a, b),) = m["contact_intervals_s"]
    assert abs(a - start) < 0.5 and abs(b - end) < 0.5  # timed as the reference configuration asks (docs/design.md)
    assert np.all(np.abs(ms["theta_rad"]) < math.radians(20)) and np.all(np.abs(sl["theta_rad"]) < math.radians(20))
    assert np.max(np.abs(ms["delta_p_bar"])) <= 3.0 and np.max(np.abs(sl["delta_p_bar"])) <= 3.0
    # after release the arms come home and settle
    tail = t > t[-1] - 2.0
    assert np.max(np.abs(sl["theta_rad"][tail])) < math.radians(1.0)
    # signs: the operator pushes +theta -> tau_md < 0; the wall resists -> tau_sd > 0
    hold = (t > a + 1.5) & (t < b - 0.5)
    assert np.all(ms["tau_ext_nm"][hold] < 0) and np.all(sl["tau_ext_nm"][hold] > 0)
    assert np.all(sl["tau_hat_nm"][hold] > 0)


def test_literal_stiff_wall_is_stable() -> None:
    r = run("contact-stiff-literal")
    assert r.metrics["contact_episodes"] >= 1
    assert r.metrics["max_penetration_deg"] < 0.05  # 28 000 N m/rad: rigid at encoder resolution
    assert np.all(np.isfinite(r.slave["theta_rad"]))


def test_same_config_and_seed_give_identical_runs() -> None:
    cfg = SimConfig(scenario="contact-soft", duration_s=14.0, seed=7).replace(
        link={"m2s_delay_s": 0.03, "s2m_delay_s": 0.02, "jitter_s": 0.005, "loss": 0.05}
    )
    a, b = simulate(cfg), simulate(cfg)
    for side in ("master", "slave"):
        for name in getattr(a, side):
            np.testing.assert_array_equal(getattr(a, side)[name], getattr(b, side)[name], err_msg=f"{side}.{name}")
    c = simulate(cfg.replace(seed=8))
    assert not np.array_equal(a.slave["theta_rad"], c.slave["theta_rad"])


def test_delay_raises_measured_rtt() -> None:
    cfg = SimConfig(scenario="free-space", duration_s=3.0)
    base = simulate(cfg).master["rtt_s"]
    slow = simulate(cfg.replace(link={"m2s_delay_s": 0.1, "s2m_delay_s": 0.1})).master["rtt_s"]
    # RTT at zero delay on the ideal rig: the slave answers in the tick the master sent (hold 0),
    # and the master, which steps first, reads that answer one tick later: one period (5 ms).
    # At 100 ms each way the answer is due exactly 40 ticks after the send: RTT = 2 D, no extra tick
    assert np.nanmedian(base) == pytest.approx(0.005, abs=1e-9)
    assert np.nanmedian(slow) == pytest.approx(0.2, abs=1e-9)


@pytest.mark.parametrize("delay_ms", [0, 5, 100, 250])
def test_slave_reference_is_the_received_master_angle_delayed_by_exactly_d(delay_ms: int) -> None:
    """The slave's position reference equals the master's encoder angle D/Ts ticks earlier, to the bit."""
    cfg = SimConfig(scenario="free-space", duration_s=4.0).replace(
        link={"m2s_delay_s": delay_ms / 1e3, "s2m_delay_s": delay_ms / 1e3}
    )
    r = simulate(cfg)
    lag = round(delay_ms / 1e3 / cfg.dt_s)
    enc, ref = r.master["theta_enc_rad"], r.slave["ref_rad"]
    # before the first sample arrives the slave holds where it is (home, 0); afterwards the
    # reference is the master's sent angle itself, not a filtered copy (bit-for-bit equality)
    np.testing.assert_array_equal(ref[lag:], enc[: len(enc) - lag])
    assert np.all(ref[:lag] == 0.0)
    # and the reference moves (the chirp), so equality is not trivially of zeros
    assert np.ptp(ref) > math.radians(20)


def test_transport_latency_is_its_own_parameter() -> None:
    """``link.transport_s`` adds to the delay the user sets: 5 ms of wire latency = one tick more."""
    cfg = SimConfig(scenario="free-space", duration_s=2.0).replace(link={"transport_s": 0.005})
    r = simulate(cfg)
    np.testing.assert_array_equal(r.slave["ref_rad"][1:], r.master["theta_enc_rad"][:-1])


def test_delay_line_preserves_order_and_drops_requested_fraction() -> None:
    clock = SimClock()
    line: DelayLine[int] = DelayLine(clock, delay_s=0.05, jitter_s=0.02, loss=0.2, seed=3)
    seen = []
    for k in range(20000):
        clock.t_s = k * 0.001
        line.send(k)
        rx = line.latest()
        if rx is not None and (not seen or seen[-1] != rx.sample):
            seen.append(rx.sample)
            assert rx.released_s >= rx.arrived_s + 0.03 - 1e-12
    assert seen == sorted(seen)
    assert line.lost / line.arrived == pytest.approx(0.2, abs=0.015)


def test_watchdog_holds_slave_and_fades_master_when_link_dies() -> None:
    """Cut master->slave for 0.5 s mid-contact: the slave holds, the master fades, both recover."""
    sim = Simulation(SimConfig(scenario="contact-soft", duration_s=16.0))
    dt = sim.dt
    refs, fades, dps = [], [], []
    while sim.k < sim.n:
        t = sim.k * dt
        cut = 14.0 <= t < 14.5  # both directions cut for half a second
        for line in (sim.m2s, sim.s2m):
            line.configure(0.0, 0.0, 1.0 if cut else 0.0)
        sim.step()
        refs.append(sim.slave.ref[0])
        fades.append(sim.master.fade)
        dps.append(sim.slave.delta_p_bar)
    master, slave = sim.master, sim.slave
    t = np.arange(len(refs)) * dt
    refs, fades, dps = np.array(refs), np.array(fades), np.array(dps)
    assert master.link_trips == 1 and slave.link_trips == 1
    # the trip happens within the 100 ms timeout (+ one tick) of the cut
    tripped = t[(fades < 1.0) & (t > 14.0)][0]
    assert tripped <= 14.0 + 0.1 + 2 * dt
    assert fades[(t > 14.35) & (t < 14.5)].max() == 0.0  # force fully faded out
    assert fades[-1] == 1.0 and master.link == "ok" and slave.link == "ok"
    # the slave's reference (the received encoder angle itself) never jumps: no step bigger than
    # one encoder count (0.088 deg) plus the resume glide's 20 deg/s over a tick (0.1 deg)
    count = 2 * math.pi / 4096
    assert np.max(np.abs(np.diff(refs[t > 13.5]))) <= count + math.radians(20.0) * dt + 1e-12
    assert np.max(np.abs(np.diff(dps[t > 13.5]))) < 0.5


@pytest.mark.parametrize(
    "change",
    [
        {"controller": "pid"},
        {"controller": "tsmc"},
        {"observer": "ndo"},
        {"observers": {"afob": {"delta": 20.0}}},
        {"gains": {"fntsmc": {"lambda_": 6.0}}},
    ],
)
def test_switching_laws_mid_contact_does_not_bump_the_valves(change: dict) -> None:  # type: ignore[type-arg]
    """At 14 s (master pushing the soft wall) both sides switch; delta P must not jump."""
    sim = Simulation(SimConfig(scenario="contact-soft", duration_s=15.0))
    dt = sim.dt
    dpm_log = []
    while sim.k < sim.n:
        if sim.k == int(14.0 / dt):
            for st in (sim.master, sim.slave):
                st.apply_side(with_values(st.side, change))
        sim.step()
        dpm_log.append(sim.master.delta_p_bar)
    steps = np.abs(np.diff(np.array(dpm_log)))
    before = steps[int(13.0 / dt) : int(14.0 / dt) - 1].max()
    at = steps[int(14.0 / dt) - 1 : int(14.0 / dt) + 5].max()
    # the master holds ~0.35 bar against the operator; a bump would be a step of that order
    assert at <= before + 0.05, (change, before, at)


@pytest.mark.parametrize("velocity", ["filter", "received"])
def test_slave_reference_rate_from_filter_or_received_omega(velocity: str) -> None:
    """Position reference: the received theta_m itself; rate: the filter's, or the sent omega_m."""
    from bilateral.link import Received
    from bilateral.sample import Sample
    from bilateral.station import ReferenceFilterParams, SlaveStation

    slave = SlaveStation(reference_filter=ReferenceFilterParams(velocity=velocity), encoder_quantum_rad=0.0)
    dt = 0.005
    for k in range(3):
        theta_m = 0.1 + 0.3 * k * dt  # the master moving at 0.3 rad/s
        sample = Sample(k, k * dt, theta_m, 0.3, 0.0, -1, 0.0)
        slave.step(0.1, 3.0, 3.0, Received(sample, k * dt, k * dt, 0.0), k * dt, dt)
        assert slave.ref[0] == theta_m  # to the bit: no filter, no glide (the arm starts there)
    if velocity == "received":
        assert slave.ref[1] == 0.3
    else:  # the 40 rad/s filter is still catching up with the ramp after 3 ticks
        assert 0.0 < slave.ref[1] < 0.3 * 0.8
