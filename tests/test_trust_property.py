"""Property: whatever one sample says, over the protocol's whole range, the real station code
keeps its actuator within what the rig does in steady state.

For every coupling and both directions, a lock-step run in stiff-wall contact is stopped mid-hold;
hypothesis then forges one sample on top of the live stream there (the live epoch, the next
sequence number, a stamp near now: the attacker that reads the stream first) with every other field
drawn from the protocol's full wire range, or a sample that is arbitrary in every field. The run
goes on 80 ticks through the door and the station, and must keep:

* the reflected torque within the slave's actuator (13.7 N m) and changing at most
  ``reflect_rate_nm_s`` x dt per tick;
* both position references inside the workspace and moving at most the rate cap per tick;
* each side's largest delta P step within that side's steady envelope (the same run without the
  forgery) plus the step that one full-rate slew of the reflected torque (master) or one capped
  reference step (slave) can make.
"""

from __future__ import annotations

import copy
import functools
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bilateral.config import SimConfig, apply
from bilateral.coupling import COUPLINGS
from bilateral.sample import FIELDS, INT_FIELDS, WIRE_RANGE, Sample
from bilateral.simulator import Simulation

K0_S = 14.5  # in contact with the stiff wall (first contact ~13.1 s), mid-hold
AFTER = 80  # ticks run after the forgery


def wire(name: str) -> st.SearchStrategy[Any]:
    lo, hi = WIRE_RANGE[name]
    if name in INT_FIELDS:
        return st.integers(int(lo), int(hi))
    return st.one_of(st.floats(lo, hi), st.sampled_from([lo, hi, 0.0, -0.0]))


FULL = {name: wire(name) for name in FIELDS}
#: what an attacker on the live stream changes; the lineage fields stay live (the door's lineage
#: tests attack those, tests/test_trust.py)
PHYSICAL = tuple(k for k in FIELDS if k not in ("seq", "epoch", "t_s"))
#: one to three physical fields over their full range, plus the stamp's offset from now
EDITS = st.tuples(
    st.dictionaries(st.sampled_from(PHYSICAL), st.just(None), min_size=1, max_size=3).flatmap(
        lambda d: st.fixed_dictionaries({k: FULL[k] for k in d})
    ),
    st.floats(-0.1, 0.1),
)


@functools.cache
def snapshot(coupling: str) -> tuple[Simulation, dict[str, dict[str, np.ndarray]]]:
    """The run stopped at K0_S, and what it does over the next AFTER ticks without a forgery."""
    cfg = apply(
        SimConfig(),
        {
            "scenario": "contact-stiff",
            "coupling": {"kind": coupling},
            "link": {"m2s_delay_s": 0.1, "s2m_delay_s": 0.1},
            "scenarios": {"hold_s": 6.0},
        },
    )
    sim = Simulation(cfg)
    while sim.k < int(K0_S / cfg.dt_s):
        sim.step()
    for rec in sim.records.values():  # the last tick is all the checks look back at (and copies are cheap)
        rec._ticks = rec._ticks[-1:]
    clean = copy.deepcopy(sim)
    for _ in range(AFTER):
        clean.step()
    r = clean.result()
    return sim, {"master": r.master, "slave": r.slave}


def run_forged(
    coupling: str, direction: str, forge: dict[str, Any], ahead_s: float | None
) -> dict[str, dict[str, np.ndarray]]:
    """``forge`` on top of the newest real sample (``ahead_s``: its stamp's offset from now), or as
    the whole sample (``ahead_s`` None)."""
    base, _ = snapshot(coupling)
    sim = copy.deepcopy(base)
    side = "slave" if direction == "m2s" else "master"
    rx = sim.inbound[side]
    real = rx.line.latest()
    assert real is not None
    if ahead_s is not None:  # the attacker that read the stream: the live epoch, the next number
        s = copy.copy(real.sample)
        for k, v in forge.items():
            setattr(s, k, v)
        s.seq += 1
        s.t_s = sim.k * sim.dt + ahead_s
    else:
        s = Sample(**forge)
    rx.accept(s, sim.k * sim.dt)
    for _ in range(AFTER):
        sim.step()
    r = sim.result()
    return {"master": r.master, "slave": r.slave}


def check(coupling: str, out: dict[str, dict[str, np.ndarray]]) -> None:
    base, clean = snapshot(coupling)
    cfg = base.config
    dt, wd, nom = cfg.dt_s, cfg.watchdog, cfg.nominal
    cap = math.radians(wd.max_ref_rate_deg_s) * dt + cfg.encoder_quantum("master") + 1e-12
    workspace = math.radians(wd.workspace_deg) + 1e-12
    m, s = out["master"], out["slave"]
    tau = m["peer_tau_nm"]
    assert np.all(np.abs(tau) <= nom.tau_max_nm + 1e-9), np.abs(tau).max()
    # no faster than the rate, except toward zero: tdpa's passivity controller may shrink the
    # reflection at once (legit runs do, 0.5 N m in a tick on the stiff wall), never grow or flip it
    step = np.diff(tau)
    shrink = (np.abs(tau[1:]) < np.abs(tau[:-1])) & (tau[1:] * tau[:-1] >= 0.0)
    assert np.all((np.abs(step) <= wd.reflect_rate_nm_s * dt + 1e-9) | (shrink & (coupling == "tdpa"))), np.abs(
        step
    ).max()
    for rec in (m, s):
        assert np.all(np.abs(rec["ref_rad"]) <= workspace)
        assert np.all(np.abs(np.diff(rec["ref_rad"])) <= cap), np.degrees(np.abs(np.diff(rec["ref_rad"])).max())
    # one full-rate slew of the reflected torque accelerates the impedance filter by rate*dt/J_d,
    # which the master's law meets with J_bar times that; one capped step of the slave's reference
    # is met by the FNTSMC's surface term (measured: at most 0.12 bar at 0.9 deg); both in bar
    slew = wd.reflect_rate_nm_s * dt / cfg.impedance.j_d * nom.j_kgm2 / nom.k_tau
    margin = {"master": slew + 0.05, "slave": 0.15}
    for side, rec in (("master", m), ("slave", s)):
        steady = np.abs(np.diff(clean[side]["delta_p_bar"])).max()
        worst = np.abs(np.diff(rec["delta_p_bar"])).max()
        assert worst <= steady + margin[side], (side, worst, steady)


SETTINGS = settings(
    max_examples=30,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@pytest.mark.parametrize("direction", ["m2s", "s2m"])
@pytest.mark.parametrize("coupling", COUPLINGS)
@SETTINGS
@given(edits=EDITS)
def test_one_forged_sample_on_the_live_stream_moves_nothing_faster(
    coupling: str, direction: str, edits: tuple[dict[str, Any], float]
) -> None:
    check(coupling, run_forged(coupling, direction, *edits))


@pytest.mark.parametrize("direction", ["m2s", "s2m"])
@pytest.mark.parametrize("coupling", ["wave", "mmt"])
@SETTINGS
@given(forge=st.fixed_dictionaries(FULL))
def test_an_arbitrary_sample_moves_nothing_faster(coupling: str, direction: str, forge: dict[str, Any]) -> None:
    check(coupling, run_forged(coupling, direction, forge, None))
