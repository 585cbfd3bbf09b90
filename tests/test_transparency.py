"""What the operator feels (bilateral/transparency.py, DESIGN 7a): every metric against a record
worked by hand, the map's rule for the best coupling, mmt's force-rate bound, the master's Z-width,
and the map from the command line (one corner of it)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from bilateral import coupling as cp
from bilateral import delaymap, zwidth
from bilateral.config import SimConfig
from bilateral.sample import Sample
from bilateral.transparency import free_space, measure, relate
from services.testbed.rig import teleop

DT = 0.005
WALL = 0.087  # rad
K_TRUE = 28.0  # N m/rad


def _record() -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """A hand-worked contact: the slave touches the wall at 10 s and rests 0.01 rad inside it from
    10.1 s (a 28 N m/rad spring: 0.28 N m); the master stays 0.002 rad ahead. The force shown is 0
    until 10.5 s, then 0.25 N m in one tick (the step), with a 0.30 N m peak at 12 s for one tick;
    the operator ramps down at 20 s over 2 s."""
    t = np.arange(0.0, 30.0, DT)
    th_s = np.where(t < 10.0, WALL - 0.01 * (10.0 - t) / 10.0, WALL + 0.01 * np.clip((t - 10.0) / 0.1, 0.0, 1.0))
    th_s = np.where(t < 10.0, np.minimum(th_s, WALL), th_s)
    th_s[t >= 22.0] = WALL - 0.02
    th_m = th_s + 0.002
    tau_e = K_TRUE * np.clip(th_s - WALL, 0.0, None)
    shown = np.where((t >= 10.5) & (t < 22.0), 0.25, 0.0)
    shown[int(round(12.0 / DT))] = 0.30
    master = {"t_s": t, "theta_rad": th_m, "peer_tau_nm": shown}
    slave = {"t_s": t, "theta_rad": th_s, "tau_ext_nm": tau_e}
    return master, slave


def test_every_transparency_metric_on_a_record_worked_by_hand() -> None:
    master, slave = _record()
    tr = measure(master, slave, WALL, 20.0, 2.0)
    # the hold's second half: from (10.005 + 1 + 20) / 2 = 15.5 s to 20 s; the slave 0.01 rad in
    assert tr["true_force_nm"] == pytest.approx(0.28)
    assert tr["shown_force_nm"] == pytest.approx(0.25)
    assert tr["steady_force_error_pct"] == pytest.approx(100 * 0.03 / 0.28)
    assert tr["peak_ratio"] == pytest.approx(0.30 / 0.28)
    assert tr["k_true_nm_rad"] == pytest.approx(K_TRUE)
    assert tr["k_felt_nm_rad"] == pytest.approx(0.25 / 0.012)  # the master 0.012 rad past the wall
    assert tr["master_offset_deg"] == pytest.approx(math.degrees(0.002))
    assert tr["master_past_wall_deg"] == pytest.approx(math.degrees(0.012))
    # onset: first contact at 10.005 s, shown >= 0.14 N m from 10.5 s; the master meanwhile moved with
    # the slave from 1 tick in (0.0005 rad) to 0.01 rad in
    assert tr["onset_s"] == pytest.approx(10.5 - 10.005)
    k0, k1 = int(round(10.005 / DT)), int(round(10.5 / DT))
    assert tr["onset_travel_deg"] == pytest.approx(math.degrees(master["theta_rad"][k1] - master["theta_rad"][k0]))
    assert tr["slave_force_ratio"] is None  # needs the reference run
    relate(tr, {"true_force_nm": 0.32})
    assert tr["slave_force_ratio"] == pytest.approx(0.28 / 0.32)


def test_the_force_step_is_the_largest_one_tick_change_from_first_contact_to_the_ramp_down() -> None:
    master, slave = _record()
    assert measure(master, slave, WALL, 20.0, 2.0)["force_step_max_nm"] == pytest.approx(0.25)
    # a 0.4 N m jump after the ramp-down began is not the approach's
    master["peer_tau_nm"][int(round(21.0 / DT))] = 0.65
    assert measure(master, slave, WALL, 20.0, 2.0)["force_step_max_nm"] == pytest.approx(0.25)


def test_a_run_that_never_touches_has_no_contact_transparency() -> None:
    master, slave = _record()
    slave["theta_rad"] = np.minimum(slave["theta_rad"], WALL - 0.001)
    assert measure(master, slave, WALL, 20.0, 2.0) == {}


def test_free_space_price_is_the_rms_of_what_the_hand_feels_and_does() -> None:
    t = np.arange(0.0, 10.0, DT)
    intent = 0.1 * np.sin(t)
    master = {
        "intent_rad": intent,
        "theta_rad": intent - 0.01,
        "peer_tau_nm": np.full_like(t, 0.2),
        "tau_ext_nm": np.where(t < 5.0, 0.3, -0.3),
    }
    fs = free_space(master, {})
    assert fs == pytest.approx({"shown_rms_nm": 0.2, "effort_rms_nm": 0.3, "hand_lag_deg": math.degrees(0.01)})
    master["intent_rad"] = np.full_like(t, np.nan)  # the scripted master: no hand, no price
    assert free_space(master, {}) == {}


def _row(
    coupling: str, verdict: str, err: float, scenario: str = "contact-stiff", delay: float = 1000.0, step: float = 0.015
) -> dict:
    return {
        "coupling": coupling,
        "scenario": scenario,
        "delay_ms": delay,
        "loss": 0.0,
        "jitter_ms": 0.0,
        "hold_s": 27.0,
        "verdict": verdict,
        "transparency": {
            "steady_force_error_pct": err,
            "peak_ratio": 1.0,
            "force_step_max_nm": step,
            "slave_force_ratio": 1.0,
            "master_offset_deg": 0.0,
            "k_felt_nm_rad": 27.0,
            "k_true_nm_rad": 28.0,
            "master_past_wall_deg": 0.1,
        },
    }


def test_the_best_coupling_is_stable_first_then_the_most_goals_then_the_smallest_force_error() -> None:
    """The rule is issue 18's (stable first, then the force error) with the transparency goals
    between: a coupling whose force jumps 0.2 N m per tick is not the best for a steadier mean."""
    rows = [
        _row("direct", "sustained", 1.0),
        _row("tdpa", "stable", 0.5, step=0.2),
        _row("mmt", "stable", 3.0),
        _row("wave", "bouncing", 0.5),
        _row("direct", "bouncing", 1.0, delay=2000.0),
        _row("mmt", "sustained", 2.0, delay=2000.0),
        _row("direct", "stable", 4.0, delay=0.0),
        _row("mmt", "stable", 3.0, delay=0.0),
    ]
    assert delaymap.goals(rows[1])["one-tick change <= 0.05 N m"] is False
    assert all(delaymap.goals(rows[2]).values()) and len(delaymap.goals(rows[2])) == 6
    best = delaymap.best(rows)
    assert best[("contact-stiff", 1000.0, 0.0)]["coupling"] == "mmt"  # type: ignore[index]
    assert best[("contact-stiff", 2000.0, 0.0)] is None  # none stable: none, whatever the errors
    assert best[("contact-stiff", 0.0, 0.0)]["coupling"] == "mmt"  # type: ignore[index]  # same goals: the error
    md = delaymap.render_markdown(rows)
    assert "| stiff | mmt (6/6, 3.0 %) | mmt (6/6, 3.0 %) | none stable |" in md
    assert delaymap.BEST_RULE in md
    literal = _row("mmt", "stable", 3.0, scenario="contact-stiff-literal")
    assert delaymap.LITERAL_GOAL in delaymap.goals(literal) and delaymap.STIFFNESS_GOAL not in delaymap.goals(literal)


def test_mmt_moves_the_rendered_force_no_faster_than_its_rate_whatever_the_model_does() -> None:
    """A model appears stiff and deep, jumps, vanishes and comes back: the force moves at most
    force_rate * dt per tick (it falls at once only where the port retreats, which it never does here)."""
    p = cp.CouplingParams(kind="mmt")
    m = cp.make(p, "master", tau_max_nm=10.0)
    assert isinstance(m, cp.MmtMaster)
    rate = p.mmt.force_rate_nm_s * DT
    theta = math.radians(8.0)
    models = (
        [(0.0, 0.0)] * 10
        + [(math.radians(5.0), 10000.0)] * 200
        + [(math.radians(7.9), 30.0)] * 100
        + [(math.radians(2.0), 500.0)] * 200
    )
    last, steps = 0.0, []
    for k, (th_w, k_w) in enumerate(models):
        s = Sample(
            k,
            k * DT,
            math.radians(5.0),
            0.0,
            0.0,
            -1,
            0.0,
            cp.CODE["mmt"],
            model_theta_rad=th_w,
            model_k_nm_rad=k_w,
            epoch=1,
            rx_ok=1,
        )
        tau = m.reflect(s, True, 1.0, theta, 0.0, 0.0, DT)
        steps.append(abs(tau - last))
        last = tau
    print(f"largest one-tick change {max(steps):.4f} N m against {rate:.4f}; final force {last:.3f} N m")
    assert max(steps) <= rate + 1e-12
    assert last > 1.0  # it does get there: 500 N m/rad, 6 deg deep, capped by tau_max


def test_the_master_renders_a_soft_wall_at_its_stiffness_and_the_stiffest_with_its_damping() -> None:
    soft = zwidth.render(SimConfig(), 30.0, 0.0, hold_s=3.0)
    stiff = zwidth.render(SimConfig(), 10000.0, 2.0, hold_s=3.0)
    print(
        f"K 30: {soft['verdict']}, felt {soft['k_felt_nm_rad']:.1f}; K 10000 B 2: {stiff['verdict']}, "
        f"felt {stiff['k_felt_nm_rad']:.0f} N m/rad, {stiff['past_wall_deg']:.3f} deg past the wall"
    )
    assert soft["verdict"] == "stable" and soft["k_felt_nm_rad"] == pytest.approx(30.0, rel=0.1)
    assert stiff["verdict"] == "stable" and stiff["k_felt_nm_rad"] > 500.0  # the arm's servo bounds it
    s = zwidth.summary([soft, stiff])
    assert s["k_max_stable_nm_rad"] == 10000.0 and s["k_felt_max_nm_rad"] == stiff["k_felt_nm_rad"]


def test_the_map_from_the_command_line_names_the_best_coupling_and_relates_to_direct(tmp_path: Path) -> None:
    proc = teleop(
        "experiment",
        "delay",
        "--quick",
        "--couplings",
        "mmt",
        "--walls",
        "soft",
        "--delays",
        "100ms",
        "--json",
        "--quiet",
        "--out",
        str(tmp_path),
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    runs = out["runs"]
    # direct always runs (the ratios are to it), and 0 ms with it
    assert {(r["coupling"], r["delay_ms"]) for r in runs if r["scenario"] == "contact-soft" and not r["loss"]} == {
        (c, d) for c in ("direct", "mmt") for d in (0.0, 100.0)
    }
    ref = next(r for r in runs if r["coupling"] == "direct" and r["delay_ms"] == 0 and r["scenario"] == "contact-soft")
    assert ref["transparency"]["slave_force_ratio"] == 1.0
    for r in runs:
        if r["scenario"] == "free-space-held":
            assert set(r["price"]) == {"l2_ms_deg", "effort_rms_nm", "hand_lag_deg"}
        else:
            assert r["verdict"] in delaymap.VERDICT_CODES and "pp_ratio" in r["verdict_margins"]
            assert isinstance(r["transparency"]["slave_force_ratio"], float)
    assert {(b["scenario"], b["delay_ms"], b["loss"]) for b in out["best"]} == {
        ("contact-soft", 0.0, 0.0),
        ("contact-soft", 100.0, 0.0),
        ("contact-soft", 1000.0, 0.1),
    }
    assert out["best_rule"] == delaymap.BEST_RULE
    assert (tmp_path / "delay_map.json").exists()
    bad = teleop("experiment", "delay", "--walls", "glass")
    assert bad.returncode == 2 and "glass: not one of soft, stiff, soft-literal, stiff-literal" in bad.stderr
