"""The adversarial run's sample attacks, re-run against real stations over Zenoh on loopback.

Every attacker reads the live stream first (the live epoch, the next sequence number, a current
stamp: services/testbed/forger.py), so nothing here relies on it being polite. Figures print with
``pytest -s``; ``teleop bench faults --hostile`` prints the same table.
"""

from __future__ import annotations

import math
import time

import pytest

from protocol.client import ask
from services.testbed import attacks
from services.testbed.rig import running_rig
from services.testbed.stalls import StallWatch

pytestmark = [pytest.mark.network]

#: The largest delta P step of one tick in legitimate runs, every coupling, scenario and delay
#: (lock-step simulator, the sweep of tests/test_trust.py's reference runs: 0.378 bar in free space).
LEGIT_DP_STEP_BAR = 0.38


#: What one stop of the machine as a whole, long enough to trip the link, may cost an attack's
#: window: the victim's link down while its newest sample is older than the margin, until the next
#: one arrives. Measured with every process of the rig and the attacker stopped 100 ms at once (as
#: this VM's host does under full load): one tick (5 ms) down, the door's verdicts unchanged.
STOP_OUTAGE_S = 0.025


def show(name: str, d: dict[str, object]) -> None:
    print(f"{name}: " + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in d.items()))


def test_an_in_range_wave_neither_throws_the_operators_arm_nor_the_slave(machine: StallWatch) -> None:
    """Old code: one s2m sample with wave = 1e4 (inside the protocol's range) made the reflected
    torque 4597 N m, the master's reference jump 153.7 deg, the arm 0 -> 75.5 deg at full 3 bar
    (delta P step 6 bar); the same on m2s took both arms near -75 deg."""
    with running_rig("--coupling", "wave") as (r, s):  # at rest, the operator's hand holding home
        for direction in ("s2m", "m2s"):
            t0 = time.monotonic()
            d = attacks.one_forgery(s, r, direction, wave=1e4)
            show(f"wave 1e4 on {direction}", d)
            assert d["door"] == {"implausible_wave": 1}
            assert d["outage_s"] <= STOP_OUTAGE_S * machine.trips_allowed(t0, direction)
            assert d["reflected_max_nm"] <= d["reflected_steady_nm"] + 0.05
            assert d["dp_step_after_bar"] <= max(d["dp_step_steady_bar"] + 0.05, LEGIT_DP_STEP_BAR)
            assert d["travel_deg"] <= 0.5


def test_forged_stamps_sequences_and_replays_cut_nothing_and_a_fake_master_is_held_to_physics(
    machine: StallWatch,
) -> None:
    """Old code: one sample 150 ms ahead cut the slave's link for 128 s; a forged sequence jump
    blocked the real samples for as long as the system had been up; 4 s of captured m2s replayed
    10 s later were accepted whole (tracking 6.1 -> 11.9 deg); a fake master at the loop's rate
    made the slave's delta P change sign 190 times a second."""
    with running_rig() as (r, s):
        for side in ("master", "slave"):
            assert ask(s, r.name, side, "scenario.start", {"name": "free-space"}).ok
        for name, direction, fields, reason in (
            ("stamp +150 ms", "m2s", {"ahead_s": 0.15}, "early"),
            ("stamp +150 ms", "s2m", {"ahead_s": 0.15}, "early"),
            ("sequence +1e9", "m2s", {"seq_step": 10**9}, "seq_jump"),
        ):
            t0 = time.monotonic()
            d = attacks.one_forgery(s, r, direction, window_s=1.5, **fields)
            show(f"{name} on {direction}", d)
            assert d["door"] == {reason: 1}
            assert d["outage_s"] <= STOP_OUTAGE_S * machine.trips_allowed(t0, name)
        t0 = time.monotonic()
        d = attacks.replay(s, r, later_s=7.0)
        show("replay of 4 s of m2s, 7 s later", d)
        assert d["door"] == {"out_of_order": d["replayed"]}
        assert d["outage_s"] <= STOP_OUTAGE_S * machine.trips_allowed(t0, "replay")
        assert d["link"] == "ok" and d["link_out"] == "ok"
        # (refused whole, the replay leaves the chirp's own delta P, which grows with its frequency)
        assert ask(s, r.name, "slave", "scenario.stop", {}).ok
        assert ask(s, r.name, "master", "scenario.stop", {}).ok
        time.sleep(1.0)
        for amplitude_deg in (0.4, 0.1):  # the door refuses the first (faster than the arm can
            # accelerate); the second is one count, what a real master's dither can do
            t0 = time.monotonic()
            f = attacks.fake_master(
                s, r, math.radians(amplitude_deg), seconds=3.0, kill=amplitude_deg == 0.4, epoch=int(amplitude_deg * 10)
            )
            show(f"fake master at the loop's rate, +-{amplitude_deg} deg", f)
            assert f["dp_step_attack_bar"] <= LEGIT_DP_STEP_BAR
            # the slave's reference stays inside what the fake master claims; after a machine stop
            # tripped the link (CI: 100 ms, the reference then spanned 1.48 deg), the slave held its
            # reference, one claim, and glides from it back onto the next: that adds at most the
            # claims' own span, once
            tripped = f["link_trips_attack"]
            assert tripped <= machine.trips_allowed(t0, f"+-{amplitude_deg} deg")
            assert f["ref_pp_attack_deg"] <= 2 * amplitude_deg * (2 if tripped else 1) + 1e-6
        assert f["dp_pp_attack_bar"] <= 2 * LEGIT_DP_STEP_BAR


def test_each_station_reports_both_directions_of_the_link_truly() -> None:
    """Old code: with s2m cut the operator lost force feedback while the master still said "link
    ok". Each sample now says whether its sender receives fresh samples, so each station reports
    the direction it receives (`link`) and the one it sends (`link_out`), as the peer sees it."""
    with running_rig() as (r, s):
        assert ask(s, r.name, "slave", "delay.set", {"loss": 1.0}).ok  # the slave receives nothing (m2s cut)

        def states() -> tuple[object, ...]:
            m, sl = (ask(s, r.name, x, "status").data for x in ("master", "slave"))
            return m["link"], m["link_out"], sl["link"], sl["link_out"]

        from services.testbed.rig import wait_until

        wait_until(lambda: states() == ("ok", "lost", "lost", "unknown"), 10.0, 0.2, "m2s reported lost on both")
        assert ask(s, r.name, "slave", "delay.set", {"loss": 0.0}).ok
        wait_until(lambda: states() == ("ok", "ok", "ok", "ok"), 10.0, 0.2, "both directions back")
