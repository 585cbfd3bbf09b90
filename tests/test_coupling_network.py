"""The delay couplings over Zenoh: real stations, contact-stiff with a long hold at 1000 ms one way
and 10 % loss. `teleop delay set` above 100 ms moves the stations from direct to mmt (with a line
saying so); mmt holds one contact episode. With tdpa (whose energy accounts must stay passive) the
same run's verdict is reported as measured."""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from bilateral.environment import wall_preset
from bilateral.metrics import contact_intervals, verdict
from bilateral.scenarios import ScenarioParams
from protocol.client import ask
from services.testbed.rig import TelemetryLog, running_rig, teleop

pytestmark = [pytest.mark.network]

HOLD_S = 12.0
WALL_RAD = math.radians(wall_preset("stiff").theta_w_deg)


Run = tuple[str, int, dict[str, np.ndarray], dict[str, np.ndarray], dict, str]


def contact_run(tmp_path: Path, coupling: str | None) -> Run:
    """One networked contact-stiff run; (verdict, episodes, slave series, master series, status, delay stderr)."""
    cfg = tmp_path / "hold.toml"
    cfg.write_text(f"[scenarios]\nhold_s = {HOLD_S}\n", encoding="utf-8")
    push = ScenarioParams(hold_s=HOLD_S).push(True)
    length = ScenarioParams(hold_s=HOLD_S).contact_length_s(True)
    with running_rig("--config", str(cfg)) as (r, s):
        tool = r.tool_args()
        if coupling is not None:
            assert teleop("coupling", "set", coupling, *tool).returncode == 0
        d = teleop(
            "delay",
            "set",
            "--m2s",
            "1000ms",
            "--s2m",
            "1000ms",
            "--loss",
            "10%",
            *tool,
            *(["--keep-coupling"] if coupling is not None else []),
        )
        assert d.returncode == 0, d.stderr
        time.sleep(2.5)  # the new delay fills the line
        log = TelemetryLog(s, r.name)
        try:
            t_start = time.monotonic()
            for side in ("slave", "master"):
                assert ask(s, r.name, side, "scenario.start", {"name": "contact-stiff"}).ok
            time.sleep(push.down_s + push.ramp_s + 3.0)
            st = {side: ask(s, r.name, side, "status").data for side in ("master", "slave")}
            slave, master = log.series("slave"), log.series("master")
        finally:
            log.close()
    assert length > push.down_s
    t = slave["mono"] - t_start
    wall = WALL_RAD
    # the verdict of the design on the networked records (the slave's down_s is the master's + 1 s of delay)
    dp = slave["delta_p_bar"]
    v, pp, _ = verdict(
        t, slave["tau_ext_nm"], slave["theta_rad"], wall, push.down_s + 1.0, dp, 3.0, quantum_rad=2 * math.pi / 4096
    )
    pre = (t > 0) & (t < push.down_s + 1.0)
    first = np.flatnonzero(slave["theta_rad"][pre] > wall)
    th, tt = slave["theta_rad"][pre], t[pre]
    episodes = len(contact_intervals(th[first[0] :] > wall, tt[first[0] :])) if first.size else 0
    print(
        f"networked contact-stiff, {HOLD_S:g} s hold, 1000 ms one-way, 10 % loss, coupling "
        f"{st['slave']['coupling']}: verdict {v}, {episodes} contact episode(s), "
        f"hold p-p {pp[0]:.3f} -> {pp[1]:.3f} N m, "
        f"energy master {st['master']['energy']}, slave {st['slave']['energy']}"
    )
    return v, episodes, slave, master, st, d.stderr


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str | None, Run]:
    """Both networked runs at once, each on its own rig (own name, own ports): they are real time
    and mostly wait, so side by side they take one run's 37 s instead of two."""
    with ThreadPoolExecutor(2) as pool:
        futures = {c: pool.submit(contact_run, tmp_path_factory.mktemp(str(c)), c) for c in (None, "tdpa")}
        return {c: f.result() for c, f in futures.items()}


def test_mmt_over_zenoh_holds_a_stiff_contact_at_one_second_with_loss(runs: dict[str | None, Run]) -> None:
    v, episodes, slave, _, st, stderr = runs[None]
    assert "switched from the direct coupling to mmt" in stderr  # the default above 100 ms, said
    assert st["master"]["coupling"] == st["slave"]["coupling"] == "mmt"
    assert not st["master"]["coupling_mismatch"] and not st["slave"]["coupling_mismatch"]
    assert episodes == 1
    assert np.nanmax(np.abs(slave["model_k_nm_rad"])) > 0  # the slave did fit and send a wall


def test_tdpa_over_zenoh_stays_passive_and_is_reported_as_measured(runs: dict[str | None, Run]) -> None:
    """TDPA's energy accounts (each station's own passivity observer) must stay passive whatever
    happens; its verdict depends on timing noise: printed, not asserted. (Direct's networked run,
    printed only, was dropped: the delay map judges direct in the simulator, and the run cost 37 s.)"""
    v, episodes, slave, master, st, _ = runs["tdpa"]
    print(f"tdpa over Zenoh, stiff wall, 1000 ms + 10 % loss: verdict {v}, {episodes} contact episode(s)")
    for side, series in (("master", master), ("slave", slave)):
        w = series["w_j"]
        print(f"tdpa {side}: min W {np.nanmin(w):.3g} J, PC dissipated {st[side]['energy']['pc_dissipated_j']:.4f} J")
        assert np.nanmin(w) >= -1e-6  # float32 telemetry of a non-negative double
    assert st["master"]["energy"]["e_in_j"] > 0 and st["slave"]["energy"]["e_out_j"] >= 0
