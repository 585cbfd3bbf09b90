"""Counterfactual replay: a recorded operator through another coupling, delay or wall
(`teleop replay FILE --what-if ...`), set beside the recorded run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bilateral.config import SimConfig, apply
from bilateral.delaymap import HOLD_S, Cell, cell
from bilateral.simulator import simulate
from bilateral.whatif import RecordedIntent, changes, counterfactual
from services.testbed.rig import ROOT


def teleop(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "services.cli", *args], cwd=ROOT, capture_output=True, text=True)


def test_recorded_intent_is_linear_between_samples_and_held_outside() -> None:
    it = RecordedIntent(np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.2, 0.2]))
    assert it(0.5) == pytest.approx((0.1, 0.2))
    assert it(1.5) == pytest.approx((0.2, 0.0))
    assert it(-1.0) == (0.0, 0.0) and it(9.0) == (0.2, 0.0)
    with pytest.raises(ValueError, match="two finite"):
        RecordedIntent(np.array([0.0, 1.0]), np.array([np.nan, 0.1]))


def test_short_names_and_dotted_keys_become_configuration_changes() -> None:
    assert changes({"coupling": "mmt", "delay": 0.5}) == {
        "coupling": {"kind": "mmt"},
        "link": {"m2s_delay_s": 0.5, "s2m_delay_s": 0.5},
    }
    assert changes({"slave.gains.fntsmc.lambda": 7.0}) == {"slave": {"gains": {"fntsmc": {"lambda": 7.0}}}}


def test_an_unchanged_counterfactual_is_the_recorded_run() -> None:
    """The recorded operator alone, nothing changed: the run comes back (the hand's intent is
    sampled at the ticks and interpolated between them, so the master may differ in the last digits)."""
    cfg = apply(SimConfig(), {"scenario": "contact-stiff"})
    recorded = simulate(cfg)
    _, again, source = counterfactual(cfg, recorded.master, {})
    assert source == "the recorded hand intent"
    dm = np.degrees(np.max(np.abs(recorded.master["theta_rad"] - again.master["theta_rad"])))
    ds = np.degrees(np.max(np.abs(recorded.slave["theta_rad"] - again.slave["theta_rad"])))
    print(f"unchanged what-if: max |Δθm| {dm:.2g} deg, max |Δθs| {ds:.2g} deg")
    assert dm < 1e-3 and ds < 1e-3
    assert again.metrics["verdict"] == recorded.metrics["verdict"]
    assert again.metrics["transparency"]["steady_force_error_pct"] == pytest.approx(
        recorded.metrics["transparency"]["steady_force_error_pct"], rel=1e-3
    )


def test_what_if_mmt_on_a_recorded_1s_direct_run_gives_the_maps_verdict(tmp_path: Path) -> None:
    """The issue's check: a recorded 1 s-delay direct run (bouncing on the stiff wall) replayed under
    mmt gives the delay map's verdict for the mmt cell (27 s hold, as the map)."""
    rec = tmp_path / "direct-1s.mcap"
    r = teleop(
        "sim", "--scenario", "contact-stiff", "--delay-ms", "1000", "--coupling", "direct",
        "--hold-s", f"{HOLD_S:g}", "--quiet", "--record", str(rec),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = teleop("replay", str(rec), "--what-if", "coupling=mmt", "--json", "--report", str(tmp_path / "w.md"))
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    the_map = cell((Cell("mmt", "contact-stiff", 1000.0), SimConfig()))
    print(
        f"recorded direct: {got['recorded']['verdict']}; what-if mmt: {got['what_if']['verdict']}, force error "
        f"{got['what_if']['transparency']['steady_force_error_pct']:.2f} %; the map's cell: {the_map['verdict']}, "
        f"{the_map['transparency']['steady_force_error_pct']:.2f} %"
    )
    assert got["recorded"]["verdict"] != "stable"  # direct bounces on the stiff wall at 1 s
    assert got["what_if"]["verdict"] == the_map["verdict"] == "stable"
    assert got["what_if"]["transparency"]["steady_force_error_pct"] == pytest.approx(
        the_map["transparency"]["steady_force_error_pct"], rel=0.05
    )
    report = (tmp_path / "w.md").read_text()
    assert f"| verdict | {got['recorded']['verdict']} | {got['what_if']['verdict']} |" in report
    assert "recorded hand intent" in report


@pytest.fixture(scope="module")
def short_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rec = tmp_path_factory.mktemp("whatif") / "r.mcap"
    r = teleop("sim", "--scenario", "free-space", "--duration", "0.5", "--quiet", "--record", str(rec))
    assert r.returncode == 0, r.stderr
    return rec


@pytest.mark.parametrize(
    ("item", "says"),
    [
        ("delay=500", "needs a unit"),
        ("loss=0.1", "needs a % sign"),
        ("coupling", "is not name=value"),
        ("coupling=nope", "nope"),
        ("no.such.key=1", "no"),
    ],
)
def test_a_bad_change_is_refused_in_one_line(item: str, says: str, short_recording: Path) -> None:
    r = teleop("replay", str(short_recording), "--what-if", item)
    assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
    assert says in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
