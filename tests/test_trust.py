"""The door every arriving sample passes (bilateral/trust.py), attacked field by field.

Each test plays one attack of the adversarial run against the pure door on a simulated clock and
says what it measured: how many real samples were lost (the outage), what got through. The
attacker is anyone who can put a sample on the key; it is never assumed to be polite.
"""

from __future__ import annotations

import math

import pytest

from bilateral.config import SimConfig
from bilateral.coupling import CODE, CouplingParams
from bilateral.link import DelayLine, SimClock
from bilateral.sample import Sample
from bilateral.trust import Door, Freshness, PeerLimits

DT = 0.005
CFG = SimConfig()
EPOCH = 4242


def door(coupling: CouplingParams = CouplingParams()) -> Door:
    return Door(PeerLimits.of(CFG, "slave"), lambda: coupling, CFG.watchdog.timeout_margin_s)


def real(
    k: int, offset_s: float = 1000.0, epoch: int = EPOCH, sender_step_s: float = 0.0, at_k: int = 10**9
) -> tuple[Sample, float]:
    """The real master's k-th sample (a slow sine) and its arrival on the receiver's clock, which
    runs ``offset_s`` ahead of the sender's; from tick ``at_k`` the sender's clock is ``sender_step_s``
    off."""
    t = k * DT
    theta = 0.2 * math.sin(t)
    s = Sample(k, t + (sender_step_s if k >= at_k else 0.0), theta, 0.2 * math.cos(t), 0.0, -1, 0.0, epoch=epoch)
    return s, t + offset_s + 2e-4


def feed(d: Door, ks: range, **kw: float) -> list[str | None]:
    out = []
    for k in ks:
        s, arrived = real(k, **kw)  # type: ignore[arg-type]
        out.append(d.check(s, arrived))
    return out


def test_a_backlog_is_dropped_by_the_senders_clock() -> None:
    d = door()
    assert feed(d, range(100)) == [None] * 100
    # a 3 s partition ends: the queued samples arrive at once, each "just arrived" at the same time
    verdicts = []
    for k in range(100, 700):
        s, _ = real(k)
        verdicts.append(d.check(s, 1000.0 + 3.5))
    assert verdicts[:580].count("stale") == 580  # sent more than 0.1 s ago by the sender's clock
    assert verdicts[-10:] == [None] * 10  # the newest 50 ms of them are fresh
    assert feed(d, range(700, 710)) == [None] * 10  # live again


@pytest.mark.parametrize("ahead_s", [0.15, 0.05, 1000.0])
def test_one_sample_stamped_in_the_future_cuts_nothing(ahead_s: float) -> None:
    """Old code: one forged sample 150 ms ahead cut the link for 128 s (its offset became the
    minimum, every real sample then looked 150 ms stale). Now the offset is the second best path
    seen: the forgery moves nothing and no real sample is lost."""
    d = door()
    feed(d, range(200))
    s, arrived = real(200)
    forged = Sample(200, s.t_s + ahead_s, s.theta_rad, s.omega_rad_s, 0.0, -1, 0.0, epoch=EPOCH)
    d.check(forged, arrived)
    after = feed(d, range(201, 2201))
    lost = len(after) - after.count(None)
    print(f"forged +{ahead_s * 1e3:g} ms: verdict on it, then {lost} of 2000 real samples lost")
    assert lost == 0


@pytest.mark.parametrize("step_s", [-5.0, -0.3, 5.0, 1000.0])
def test_a_clock_step_of_the_sender_is_relearnt_within_a_second(step_s: float) -> None:
    """A sender whose clock steps (a suspended host, an NTP-disciplined clock used by mistake): the
    old code dropped every sample for about 1000 x the step (83 min for 5 s). Forward (samples look
    early): re-learnt on the second sample. Back (samples look stale): re-learnt once they have
    been steady for a second, with one line saying so."""
    d = door()
    feed(d, range(400))
    after = feed(d, range(400, 1400), sender_step_s=step_s, at_k=400)
    lost = after.index(None) if None in after else len(after)
    print(
        f"sender clock {step_s:+g} s: {lost} samples ({lost * DT:.3f} s) lost, then {after[lost:].count(None)} "
        f"of {len(after) - lost} accepted; {d.events}"
    )
    assert lost * DT <= 1.05
    assert after[lost:].count(None) == len(after) - lost
    assert d.freshness.relearned == 1 and any("re-learnt" in e for e in d.events)


def test_a_receiver_clock_step_back_is_relearnt_and_the_delay_line_keeps_releasing() -> None:
    """The receiving station's own clock steps back 5 s (old code: cut off for good)."""
    clock = SimClock(1000.0)
    line: DelayLine[Sample] = DelayLine(clock, delay_s=0.05)
    d = door()
    got = []
    for k in range(2000):
        clock.t_s = 1000.0 + k * DT - (5.0 if k >= 1000 else 0.0)
        s, _ = real(k)
        if d.check(s, clock.t_s) is None:
            line.send(s, d.arrival_s)
        rx = line.latest()
        got.append(rx.sample.seq if rx is not None else -1)
    # 0.05 s after the step, the released sample is again one sent 0.05 s earlier
    assert got[-1] == 1999 - 10
    assert got[1000 + 12] >= 1000, got[995:1020]


def test_a_forged_sequence_jump_does_not_block_the_real_samples() -> None:
    """Old code: one sample with a huge sequence number made every real one "out of order" for as
    long as the system had been up (917 dropped at 4.6 s). A jump larger than the fastest station
    could count since the last sample is refused."""
    d = door()
    feed(d, range(100))
    s, arrived = real(100)
    s.seq = 10**12
    assert d.check(s, arrived) == "seq_jump"
    assert feed(d, range(100, 1100)) == [None] * 1000


def test_a_partition_ends_with_a_sequence_jump_that_is_accepted() -> None:
    d = door()
    feed(d, range(100))
    # 10 s later (2000 samples dropped by the network), the next one
    s, arrived = real(2100)
    assert d.check(s, arrived) is None


def test_a_replay_of_captured_samples_is_refused() -> None:
    """Old code: 4 s of captured m2s re-injected 10 s later was accepted whole (a sequence at most
    half the last counted as a restarted sender); tracking error 6.1 -> 11.9 deg."""
    d = door()
    captured = [real(k) for k in range(800)]
    feed(d, range(2800))
    replayed = [d.check(s, a + 10.0) for s, a in captured]
    assert set(replayed) == {"out_of_order"}


def test_a_restarted_peer_is_followed_and_its_old_run_cannot_be_replayed() -> None:
    d = door()
    old_run = [real(k, epoch=1) for k in range(400)]
    for s, a in old_run:
        assert d.check(s, a) is None
    # the peer restarts 0.5 s later: a new epoch, its sequence from 0, its clock elsewhere
    new = [d.check(*real(k, offset_s=1002.5 - k * 0.0 + 0.0, epoch=2)) for k in range(0, 400)]
    assert new == [None] * 400
    assert any("restarted" in e for e in d.events)
    # a replay of the old run is refused, whatever its sequence numbers
    assert {d.check(s, a + 5.0) for s, a in old_run[:50]} == {"replayed"}


def test_a_second_live_sender_on_the_key_is_refused() -> None:
    """Two masters on one rig (or an attacker with its own epoch): the one already live keeps the
    link; the other is dropped and counted as foreign."""
    d = door()
    verdicts = []
    for k in range(400):
        verdicts.append(d.check(*real(k)))
        intruder, a = real(k, epoch=999)
        verdicts.append(d.check(intruder, a + 1e-4))
    assert verdicts[0::2] == [None] * 400
    assert set(verdicts[1::2]) == {"foreign_epoch"}


@pytest.mark.parametrize(
    "field,value,reason",
    [
        ("theta_rad", math.radians(95.0), "implausible_theta"),
        ("omega_rad_s", 500.0, "implausible_omega"),
        ("tau_hat_nm", 30.0, "implausible_torque"),
        ("tau_r_nm", -30.0, "implausible_torque"),
        ("theta_rad", 0.3, "implausible_motion"),  # 17 deg in one tick at rest
        ("omega_rad_s", 8.0, "implausible_acceleration"),
        ("e_in_j", 1e6, "implausible_energy"),  # old code: pinned tdpa's W at 1e6 J for good
        ("e_out_j", 1.0, "implausible_energy"),
    ],
)
def test_what_the_peers_rig_cannot_do_is_dropped(field: str, value: float, reason: str) -> None:
    d = door()
    feed(d, range(100))
    s, a = real(100)
    setattr(s, field, value)
    assert d.check(s, a) == reason
    assert feed(d, range(100, 110)) == [None] * 10


def test_energies_grow_no_faster_than_the_ports_largest_power() -> None:
    d = door()
    feed(d, range(100))
    lim = PeerLimits.of(CFG, "slave")
    s, a = real(100)
    s.e_in_j = 0.9 * lim.power_max_w * DT
    assert d.check(s, a) is None
    s2, a2 = real(101)
    s2.e_in_j = s.e_in_j - 1e-6  # an energy never shrinks
    assert d.check(s2, a2) == "implausible_energy"


def test_a_wave_in_range_for_the_protocol_but_not_for_the_port_is_dropped() -> None:
    """Old code: one s2m sample with wave = 1e4 (inside the protocol's +-1e4) gave the operator 4597 N m."""
    params = CouplingParams(kind="wave")
    d = door(params)
    feed(d, range(100))
    s, a = real(100)
    s.coupling, s.wave = CODE["wave"], 1e4
    assert d.check(s, a) == "implausible_wave"
    b = params.wave.b_nms_rad
    s2, a2 = real(100)
    s2.coupling = CODE["wave"]
    s2.wave = (b * (abs(s2.omega_rad_s) + math.radians(180.0)) + 13.0) / math.sqrt(2 * b)  # what a port can carry
    assert d.check(s2, a2) is None


def test_a_wall_model_outside_the_workspace_is_dropped() -> None:
    params = CouplingParams(kind="mmt")
    d = door(params)
    feed(d, range(100))
    s, a = real(100)
    s.coupling, s.model_k_nm_rad, s.model_theta_rad = CODE["mmt"], 28.0, -6.0
    assert d.check(s, a) == "implausible_model"


def test_freshness_alone_follows_a_slow_drift_and_judges_late_samples() -> None:
    f = Freshness(max_late_s=0.1)
    for k in range(2000):  # the receiver's clock gains 50 us/s on the sender's (50 ppm)
        assert f.check(k * DT, 10.0 + k * DT * (1 + 5e-5)) is None
    assert f.check(2000 * DT, 10.0 + 2000 * DT * (1 + 5e-5) + 0.15) == "stale"


@pytest.mark.parametrize("coupling", ["direct", "tdpa", "wave", "mmt"])
def test_legitimate_runs_never_trip_the_door(coupling: str) -> None:
    """Every sample of real stations passes: the walls (scaled and literal), delay, loss and jitter,
    and the RTOB driving both laws (the liveliest estimate). A door that drops a real sample is a
    bug, not caution. (The wider sweep, 136 runs, was run once by hand for the note.)"""
    from bilateral.config import apply
    from bilateral.simulator import simulate

    runs = [
        ("contact-stiff", 1.0, 0.1, 0.02, "afob"),
        ("contact-stiff-literal", 0.25, 0.0, 0.0, "afob"),
        ("free-space", 0.1, 0.0, 0.0, "afob"),
    ]
    if coupling == "direct":
        runs.append(("contact-soft-literal", 0.0, 0.0, 0.0, "rtob"))
    for scn, d, loss, jitter, obs in runs:
        side = {"observer": obs}
        over = {
            "scenario": scn,
            "coupling": {"kind": coupling},
            "master": side,
            "slave": side,
            "link": {"m2s_delay_s": d, "s2m_delay_s": d, "loss": loss, "jitter_s": jitter},
        }
        if scn != "free-space":
            over["scenarios"] = {"hold_s": 3.0}
        r = simulate(apply(SimConfig(), over))
        assert r.drops == {"master": {}, "slave": {}}, (scn, d, obs, r.drops)


def test_the_mmt_slave_keeps_its_wall_model_near_where_it_felt_the_contact() -> None:
    """Old code: a legitimate mmt slave sent wall angles of -15.4 rad (stiff wall, 250 ms): its fitted
    line was nearly flat and crossed zero far away; the master dropped 62 of 81 such samples live."""
    from bilateral.config import apply
    from bilateral.simulator import Simulation

    cfg = apply(
        SimConfig(),
        {
            "scenario": "contact-stiff",
            "coupling": {"kind": "mmt"},
            "scenarios": {"hold_s": 3.0},
            "link": {"m2s_delay_s": 0.25, "s2m_delay_s": 0.25},
        },
    )
    sim = Simulation(cfg, keep_log=True)
    r = sim.run()
    sent = [s for _, s in sim.logs["slave"].sent]
    angles = [s.model_theta_rad for s in sent if s.model_k_nm_rad != 0.0]
    assert angles and max(abs(a) for a in angles) <= math.radians(5.0 + 5.0 + 1.0)  # the wall at 5 deg, 5 deg reach
    assert r.drops["master"] == {}
