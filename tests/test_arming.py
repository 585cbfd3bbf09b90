"""Arming (bilateral/arming.py) in the lock-step simulator: the station code the networked stations
run. Disarmed, the arms are not coupled; an arm request aligns the slave onto the master without a
jump, then couples them; the watchdog uncouples an unstable coupling and says why."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bilateral.arming import CODE, ArmingMachine, ArmingParams
from bilateral.config import SimConfig, apply
from bilateral.plant import simulated
from bilateral.simulator import Simulation, simulate


def explicit(**over: object) -> SimConfig:
    return apply(SimConfig(), {"arming": {"mode": "explicit"}, **over})


def run_until(sim: Simulation, t_s: float) -> None:
    while sim.k * sim.dt < t_s:
        sim.step()


def test_the_simulator_is_armed_from_the_start_and_its_records_say_so() -> None:
    r = simulate(apply(SimConfig(), {"duration_s": 1.0}))
    for rec in (r.master, r.slave):
        assert np.all(rec["armed"] == CODE["armed"])


def test_disarmed_stations_do_not_couple_and_an_arm_aligns_then_couples_without_a_jump() -> None:
    sim = Simulation(explicit(scenario="manual", duration_s=30.0))
    hand = simulated(sim.master_plant).world  # type: ignore[union-attr]
    hand.move_hand(math.radians(20.0))  # the operator moves the master while disarmed
    run_until(sim, 4.0)
    st = sim.result()
    assert st.master["armed"][-1] == st.slave["armed"][-1] == CODE["disarmed"]
    assert math.degrees(st.master["theta_rad"][-1]) > 10.0  # the master moved with the hand
    assert abs(math.degrees(st.slave["theta_rad"][-1])) < 0.5  # the slave held where it was
    assert np.all(st.master["fade"] == 0.0)  # and the operator was shown no force
    for side in ("slave", "master"):
        sim.perform(side, "arm", {"now_s": sim.k * sim.dt})
    run_until(sim, 12.0)
    r = sim.result()
    t = r.t
    codes = {side: rec["armed"] for side, rec in (("master", r.master), ("slave", r.slave))}
    for side, c in codes.items():  # 0 -> 1 -> 2, each once, in order
        changes = c[np.flatnonzero(np.diff(c)) + 1]
        assert changes.tolist() == [1, 2], (side, changes)
    t_armed = {side: t[np.argmax(c == 2)] for side, c in codes.items()}
    assert t_armed["master"] >= t_armed["slave"]  # the master follows the slave's word
    armed_at = int(np.argmax(codes["slave"] == 2))
    err = math.degrees(r.slave["theta_rad"][armed_at] - r.master["theta_rad"][armed_at])
    print(f"armed {t_armed['slave'] - 4.0:.2f} s after the request, slave {err:+.2f} deg off the master")
    assert abs(err) <= 2.0 + 0.5  # within the bound (the master's sample is one tick old)
    # no jump: the slave glided at the resume speed, its valves stepped no more than in steady state
    w = np.degrees(np.abs(np.diff(r.slave["ref_rad"]))) / sim.dt
    count_deg = 360.0 / 4096  # the master's angle it glides onto moves by one encoder count at a time
    print(f"slave reference speed while aligning and armed: at most {w.max():.1f} deg/s")
    assert w.max() <= 1.875 * 20.0 + count_deg / sim.dt  # minimum jerk peaks at 1.875x its mean (20 deg/s)
    dp = np.abs(np.diff(r.slave["delta_p_bar"]))
    steady = np.abs(np.diff(st.slave["delta_p_bar"][200:])).max()
    print(f"slave delta P step: aligning/arming {dp[800:].max():.4f} bar, disarmed hold {steady:.4f} bar")
    assert dp[800:].max() <= max(steady, 0.38)
    fade = r.master["fade"]
    assert fade[-1] == 1.0 and np.all(fade[t < t_armed["master"]] == 0.0)  # force only once armed


@pytest.mark.parametrize("why", ["request", "peer"])
def test_a_disarm_uncouples_both_and_rearming_is_explicit(why: str) -> None:
    sim = Simulation(explicit(scenario="free-space", duration_s=12.0))
    for side in ("slave", "master"):
        sim.perform(side, "arm", {"now_s": 0.0})
    run_until(sim, 4.0)
    assert sim.master.arming.armed and sim.slave.arming.armed
    sim.perform("slave", "disarm", {"why": "test", "now_s": sim.k * sim.dt})
    run_until(sim, 8.0)
    assert sim.slave.arming.state == sim.master.arming.state == "disarmed"
    assert sim.master.arming.why == "the slave is disarmed"
    r = sim.result()
    assert r.master["fade"][-1] == 0.0
    held = r.slave["ref_rad"][r.t > 5.0]
    assert np.ptp(held) < math.radians(0.01)  # the slave holds while the master follows its chirp
    assert np.ptp(r.master["theta_rad"][r.t > 5.0]) > math.radians(5.0)


def test_the_watchdog_disarms_on_a_saturated_valve_and_on_generated_energy() -> None:
    m = ArmingMachine(ArmingParams(mode="explicit", saturation_s=0.5))
    m.arm(0.0)
    m.aligned(0.1, 0.5)
    assert m.armed
    for k in range(99):
        m.watch(0.1 + k * 0.005, 0.005, 3.0, 3.0, 0.0)
    assert m.armed  # 0.495 s at the limit
    m.watch(0.6, 0.005, -3.0, 3.0, 0.0)
    assert m.state == "disarmed" and "at its limit" in m.why
    m = ArmingMachine(ArmingParams(mode="explicit", generated_j=0.5, window_s=2.0))
    m.arm(0.0)
    m.aligned(0.0, 0.0)
    for k in range(400):  # W rises then falls 0.4 J: not enough
        m.watch(k * 0.005, 0.005, 0.0, 3.0, 1.0 - 0.001 * max(0, k - 200))
    assert m.armed
    m.watch(2.005, 0.005, 0.0, 3.0, 0.45)  # 0.55 J generated within 2 s
    assert m.state == "disarmed" and "generated 0.55 J" in m.why
    auto = ArmingMachine(ArmingParams())
    auto.watch(0.0, 0.005, 3.0, 3.0, -100.0)
    auto.disarm("x", 0.0)
    assert auto.armed  # mode auto never disarms


def armed_run(coupling: str, scenario: str, delay_ms: float) -> Simulation:
    from bilateral.delaymap import Cell

    cfg = apply(Cell(coupling, scenario, delay_ms).config(SimConfig()), {"arming": {"mode": "explicit"}})
    sim = Simulation(cfg)
    for side in ("slave", "master"):
        sim.perform(side, "arm", {"now_s": 0.0})
    sim.run()
    return sim


@pytest.mark.parametrize(
    "coupling,scenario,delay_ms",
    [
        ("mmt", "contact-soft-literal", 1000),  # the map's largest energy generated in 2 s while stable: 0.066 J
        ("direct", "contact-stiff", 500),  # 0.059 J
        ("tdpa", "contact-stiff-literal", 250),  # 0.049 J
    ],
)
def test_the_watchdog_leaves_the_maps_stable_runs_armed(coupling: str, scenario: str, delay_ms: float) -> None:
    sim = armed_run(coupling, scenario, delay_ms)
    for st in (sim.master, sim.slave):
        assert st.arming.armed, (st.arming.why, coupling, scenario, delay_ms)
    assert sim.result().metrics["verdict"] == "stable"  # (the same run as the map's: nothing tripped)


def test_the_watchdog_disarms_a_divergent_coupling_and_the_arms_stop_moving() -> None:
    """direct at 2000 ms against the literal soft wall: the map's run throws both arms to 19 deg."""
    sim = armed_run("direct", "contact-soft-literal", 2000)
    whys = {side: (st.arming.state, st.arming.why) for side, st in (("master", sim.master), ("slave", sim.slave))}
    print(whys)
    first = min(sim.master.arming.entered_s, sim.slave.arming.entered_s)
    assert {w[0] for w in whys.values()} == {"disarmed"}
    assert any("the channel generated" in w[1] for w in whys.values()), whys
    r = sim.result()
    late = r.t > first + 3.0
    peak = max(np.degrees(np.abs(rec["theta_rad"])).max() for rec in (r.master, r.slave))
    print(f"disarmed at {first:.2f} s; largest angle {peak:.1f} deg (armed throughout: 18.8-19.2)")
    assert peak < 15.0
    assert np.ptp(r.slave["ref_rad"][late]) < math.radians(0.01)  # the slave holds after the disarm
