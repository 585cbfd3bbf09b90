"""Safety rules that need no process: delay changes, non-finite recovery, hand-overs from the applied
torque, stability bounds, whole-change validation (what arrives: tests/test_trust.py)."""

from __future__ import annotations

import math

import pytest

from bilateral.config import SimConfig
from bilateral.link import DelayLine, Received, SimClock
from bilateral.model import NominalParams
from bilateral.observers import AfobParams, afob_stability
from bilateral.params import with_values
from bilateral.sample import Sample
from bilateral.simulator import make_door
from bilateral.station import MasterStation, SideParams, SlaveStation, side_problems


def test_lowering_the_delay_releases_what_waited_for_the_old_one() -> None:
    clock = SimClock()
    line: DelayLine[int] = DelayLine(clock, delay_s=10.0)
    for k in range(2400):  # 12 s at 5 ms
        clock.t_s = k * 0.005
        line.send(k)
        line.latest()
    newest_before = line.latest()
    assert newest_before is not None and newest_before.sample == 399  # what arrived 10 s ago
    line.configure(0.0)
    rx = line.latest()
    assert rx is not None and rx.sample == 2399  # at once the newest: no 10 s false link loss
    assert clock.now() - rx.arrived_s <= 0.005


def test_afob_stability_bound_at_the_running_period() -> None:
    assert afob_stability(AfobParams(), 0.005) == []  # the paper's values: gain 0.05
    ((key, why),) = afob_stability(AfobParams(kappa0=1e6, delta=1e4), 0.005)
    assert key == "delta" and "at most 1: delta <= 200 here" in why
    assert afob_stability(AfobParams(m=1e-3), 0.005)[0][0] == "m"
    assert afob_stability(AfobParams(a=200.0), 0.005)[0][0] == "a"
    assert afob_stability(AfobParams(delta=200.0), 0.005) == []  # the bound itself: measured stable
    assert afob_stability(AfobParams(m=1e-3), 0.001) == []  # fine at 1 kHz


def test_a_change_that_cannot_be_built_is_refused_whole() -> None:
    """varsigma = 1e-300 overflows when FNTSMC is built; with afob.delta = 20 in the same change,
    nothing may be applied (today's failure: the observers were rebuilt before the law raised)."""
    side = SideParams()
    change = with_values(side, {"gains": {"fntsmc": {"varsigma": 1e-300}}, "observers": {"afob": {"delta": 20.0}}})
    problems = side_problems(change, NominalParams(), 0.005)
    assert problems and problems[0][0] == "gains.fntsmc" and "OverflowError" in problems[0][1]
    st = SlaveStation(encoder_quantum_rad=0.0)
    with pytest.raises(ArithmeticError):
        st.apply_side(change)
    assert st.side == side and st.bank.afob.p.delta == 10.0  # nothing changed


def step(st: MasterStation | SlaveStation, k: int, rx: Received[Sample] | None = None) -> float:
    return st.step(0.01, 3.2, 2.8, rx, k * 0.005, 0.005)[0]


def test_a_non_finite_observer_restarts_by_itself_and_never_crosses_a_hand_over() -> None:
    st = MasterStation(encoder_quantum_rad=0.0)
    for k in range(20):
        step(st, k)
    st.bank.afob.tau_hat = math.nan  # as a diverged law leaves it
    dp = step(st, 20)
    assert math.isfinite(dp) and st.observer_resets == 1 and math.isfinite(st.bank.estimates["afob"])
    st.bank.estimates["ndo"] = math.inf
    st.apply_side(with_values(st.side, {"observers": {"ndo": {"gain": 12.0}}}))
    assert all(math.isfinite(v) for v in st.bank.estimates.values())  # the rebuilt bank starts finite


def test_a_hand_over_starts_from_the_applied_torque() -> None:
    st = MasterStation(encoder_quantum_rad=0.0)
    for k in range(20):
        step(st, k)
    st.tau_cmd_nm = 3e6  # an unclamped command left by a diverged law
    st.apply_side(st.side.replace(controller="pid"))
    step(st, 20)
    # the hand-over offset comes from what the valves could apply (13.7 N m), not 3e6 N m
    assert abs(st.tau_cmd_nm) <= NominalParams().tau_max_nm + 1.0


def test_the_slave_reference_rate_is_bounded_whatever_arrives() -> None:
    st = SlaveStation(encoder_quantum_rad=0.0)
    refs = []
    for k in range(40):
        theta = 0.0 if k < 20 else 1.5  # a forged jump of 86 deg (inside the workspace)
        rx = Received(Sample(k, k * 0.005, theta, 0.0, 0.0, -1, 0.0), k * 0.005, k * 0.005, 0.0)
        step(st, k, rx)
        refs.append(st.ref[0])
    steps = [abs(b - a) for a, b in zip(refs, refs[1:], strict=False)]
    assert max(steps) <= math.radians(180.0) * 0.005 + 1e-12  # 180 deg/s, never the jump
    door = make_door("slave", SimConfig(), st)
    assert door.check(Sample(0, 0.0, math.radians(120), 0.0, 0.0, -1, 0.0), 0.0) == "implausible_theta"  # > 90 deg
    assert door.check(Sample(0, 0.0, 0.1, 0.0, 900.0, -1, 0.0), 0.0) == "implausible_torque"  # no muscle pushes 900


def test_a_burst_of_held_back_samples_is_caught_up_at_the_masters_pace() -> None:
    """The master moves at 40 deg/s; its samples are held back 40 ms (8 ticks), within the
    watchdog's margin, then all delivered together. The slave's reference must not catch up the
    1.6 deg of that time in one tick: it moves no faster than the master's sent speed plus the
    resume speed (20 deg/s) and a count, and it is back on the live angle soon after."""
    dt, speed = 0.005, math.radians(40.0)
    count = 2 * math.pi / 4096
    st = SlaveStation(encoder_quantum_rad=count)
    refs, newest = [], None
    for k in range(120):
        held_back = 40 <= k < 48  # nothing arrives for 8 ticks; then the newest of them
        if not held_back:
            newest = Received(Sample(k, k * dt, speed * k * dt, speed, 0.0, -1, 0.0), k * dt, k * dt, 0.0)
        step(st, k, newest)
        refs.append(st.ref[0])
    steps = [abs(b - a) for a, b in zip(refs, refs[1:], strict=False)]
    bound = (speed + math.radians(20.0)) * dt + count
    assert max(steps[:39]) == pytest.approx(speed * dt)  # before: the master's own 0.2 deg per tick
    assert math.degrees(max(steps)) <= math.degrees(bound) + 1e-9  # 0.39 deg, not the 1.6 deg jump
    assert st.catch_ups > 0
    assert refs[-1] == pytest.approx(speed * 119 * dt)  # caught up: on the live angle again
    assert st.link_trips == 0  # a hiccup within the margin is not a link loss


def test_normal_running_never_meets_the_catch_up_bound() -> None:
    from bilateral.simulator import SimConfig, Simulation

    for scenario in ("free-space", "contact-stiff"):
        sim = Simulation(SimConfig(scenario=scenario))
        sim.run()
        assert sim.slave.catch_ups == 0, scenario
