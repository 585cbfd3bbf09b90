"""The delay couplings (bilateral/coupling.py): energy bookkeeping by hand, the passivity
controllers' guarantee, the wave channel's energy identity, drift, the verdict rule on synthetic
series, determinism, and the properties the stability map rests on (short runs of the simulator)."""

from __future__ import annotations

import collections
import math

import numpy as np
import pytest

from bilateral import coupling as cp
from bilateral.config import SimConfig, apply
from bilateral.metrics import verdict
from bilateral.params import ConfigError
from bilateral.sample import Sample
from bilateral.simulator import Simulation, simulate

DT = 0.005


def sample(**kw: float) -> Sample:
    s = Sample(0, 0.0, 0.0, 0.0, 0.0, -1, 0.0)
    for k, v in kw.items():
        setattr(s, k, v)
    return s


def test_energy_bookkeeping_by_hand_three_ticks_in_out_and_a_lost_sample() -> None:
    """TDPA master, Ts = 5 ms. Tick 1: tau_r 0.5, omega +0.2 -> 0.1 W in, E_in 0.5 mJ. Tick 2: the
    slave's E_in 2 mJ arrives; omega -0.4 -> 0.2 W out, E_out 1 mJ, W = 1 mJ. Tick 3: that sample
    is lost (the newest stays); omega -0.8 would take 2 mJ out and W to -1 mJ, so the PC's damper
    alpha = 1 mJ / (Ts 0.64) = 0.3125 halves tau_r to 0.25: 1 mJ out, W = 0, 1 mJ dissipated."""
    m = cp.make(cp.CouplingParams(kind="tdpa"), "master", tau_max_nm=10.0)
    assert isinstance(m, cp.MasterCoupling)
    s = sample(tau_hat_nm=0.5, e_in_j=0.0, coupling=cp.CODE["tdpa"])
    assert m.reflect(s, True, 1.0, 0.0, 0.2, 0.0, DT) == pytest.approx(0.5)
    assert m.energy.e_in_j == pytest.approx(0.5e-3) and m.energy.e_out_j == 0.0
    s2 = sample(tau_hat_nm=0.5, e_in_j=2e-3, coupling=cp.CODE["tdpa"])
    assert m.reflect(s2, True, 1.0, 0.0, -0.4, 0.0, DT) == pytest.approx(0.5)
    assert m.energy.e_out_j == pytest.approx(1e-3) and m.energy.w_j == pytest.approx(1e-3)
    tau = m.reflect(s2, False, 1.0, 0.0, -0.8, 0.0, DT)  # lost: the newest received is still s2
    assert tau == pytest.approx(0.25)
    assert m.energy.e_out_j == pytest.approx(2e-3)
    assert m.energy.w_j == pytest.approx(0.0, abs=1e-15)
    assert m.energy.pc_j == pytest.approx(1e-3)
    # an older (smaller) peer energy, or a bad one, never raises W
    m.energy.observe(1e-3)
    m.energy.observe(float("nan"))
    assert m.energy.peer_in_j == pytest.approx(2e-3)


def run(
    kind: str,
    scenario: str = "contact-stiff",
    delay_s: float = 0.0,
    hold_s: float = 3.0,
    loss: float = 0.0,
    jitter_s: float = 0.0,
    seed: int = 0,
    **extra: object,
):  # type: ignore[no-untyped-def]
    over: dict[str, object] = {
        "scenario": scenario,
        "seed": seed,
        "coupling": {"kind": kind, **extra},
        "link": {"m2s_delay_s": delay_s, "s2m_delay_s": delay_s, "loss": loss, "jitter_s": jitter_s},
    }
    if scenario != "free-space":
        over["scenarios"] = {"hold_s": hold_s}
    return simulate(apply(SimConfig(), over))


@pytest.mark.parametrize("delay_s,loss", [(0.1, 0.0), (0.5, 0.0), (1.0, 0.1), (2.0, 0.0)])
def test_tdpa_observers_are_never_negative_after_their_controllers(delay_s: float, loss: float) -> None:
    r = run("tdpa", delay_s=delay_s, loss=loss, jitter_s=0.02 if loss else 0.0)
    for side in ("master", "slave"):
        w = getattr(r, side)["w_j"]
        print(
            f"tdpa {delay_s * 1e3:g} ms loss {loss:g}: {side} min W {w.min():.3g} J, "
            f"PC dissipated {getattr(r, side)['pc_j'][-1] * 1e3:.2f} mJ"
        )
        assert w.min() >= -1e-12
    assert r.metrics["channel_energy_generated_j"] <= 1e-3


def _wave_channel(d: int, n: int, loss: float, filter_hz: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Wave master and slave over a d-tick channel: (E_in - E_out at the ports, energy in flight).
    ``filter_hz`` 0: the master's filter off, which the schema refuses (it diverged at 100 ms in
    the loop) but the channel's bookkeeping alone is exact only without it."""
    wave = cp.WaveParams(b_nms_rad=3.0, filter_hz=filter_hz or 5.0, drift_gain_per_s=0.0)
    if not filter_hz:
        object.__setattr__(wave, "filter_hz", 0.0)
    params = cp.CouplingParams(kind="wave", wave=wave)
    # ideal ports (no rig limit): this checks the channel's bookkeeping, and its velocity source
    # drives the torque far past any muscle (300 N m at d = 1)
    m, s = cp.WaveMaster(params, math.inf), cp.WaveSlave(params, 0.0)
    rng = np.random.default_rng(7)
    m2s: collections.deque[float | None] = collections.deque([None] * d)
    s2m: collections.deque[float | None] = collections.deque([None] * d)
    balance, stored = np.zeros(n), np.zeros(n)
    code = cp.CODE["wave"]
    for k in range(n):
        t = k * DT
        w_m = 0.6 * math.sin(2.3 * t) + 0.2 * math.sin(11.0 * t)
        tau_s = max(0.0, 0.8 * math.sin(1.7 * t))  # a wall that pushes back now and then
        v = s2m.popleft()
        m.reflect(sample(wave=v or 0.0, coupling=code), v is not None, 1.0, 0.0, w_m, 0.0, DT)
        m2s.append(m.wave if rng.random() >= loss else None)
        u = m2s.popleft()
        s.reference(sample(wave=u or 0.0, coupling=code), u is not None, 0.0, 0.0, tau_s, DT)
        s2m.append(s.wave if rng.random() >= loss else None)
        balance[k] = (m.energy.e_in_j + s.energy.e_in_j) - (m.energy.e_out_j + s.energy.e_out_j)
        stored[k] = sum(0.5 * x * x * DT for x in (*m2s, *s2m) if x is not None)
    return balance, stored


@pytest.mark.parametrize("d", [1, 20, 200])
def test_the_wave_channel_stores_exactly_what_its_ports_took_in(d: int) -> None:
    balance, stored = _wave_channel(d, 4000, loss=0.0)
    assert np.max(np.abs(balance - stored)) <= 1e-9
    assert stored.max() > 1e-3  # it did carry energy


@pytest.mark.parametrize("d,loss,filter_hz", [(20, 0.1, 0.0), (200, 0.3, 0.0), (100, 0.1, 5.0)])
def test_the_wave_channel_never_generates_energy_with_loss_or_its_filter(d: int, loss: float, filter_hz: float) -> None:
    balance, _ = _wave_channel(d, 4000, loss=loss, filter_hz=filter_hz)
    assert balance.min() >= -1e-12


def test_wave_impedance_below_the_diverging_range_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"b_nms_rad.*allowed \[2, 10\]"):
        apply(SimConfig(), {"coupling": {"kind": "wave", "wave": {"b_nms_rad": 0.5}}})
    with pytest.raises(ConfigError, match=r"filter_hz.*allowed \(0, 100\]"):
        apply(SimConfig(), {"coupling": {"kind": "wave", "wave": {"filter_hz": 0.0}}})


@pytest.mark.parametrize("kind", ["tdpa", "mmt"])
def test_drift_is_gone_within_two_seconds_of_release(kind: str) -> None:
    r = run(kind, delay_s=1.0)
    drift = r.metrics["drift_after_release_deg"]
    print(f"{kind} stiff 1000 ms: drift 2 s after release {drift:.3f} deg")
    assert drift < 0.5


def _synthetic(kind: str) -> tuple[str, list[float]]:
    t = np.arange(0.0, 30.0, DT)
    wall = 0.087
    theta = np.where((t > 10) & (t < 22), wall + 0.005, 0.0)
    base = np.where((t > 10) & (t < 22), 0.6, 0.0)
    dp = np.zeros_like(t)
    tau = base.copy()
    if kind == "sustained":
        tau = base + 0.3 * np.sin(2 * np.pi * 2 * t) * (t > 10)
    if kind == "decaying":
        tau = base + 0.3 * np.exp(-(t - 10) / 1.5) * np.sin(2 * np.pi * 2 * t) * (t > 10)
    if kind == "bouncing":
        theta = np.where((t > 10) & (t < 22) & ~((t > 14) & (t < 14.2)), wall + 0.005, 0.0)
    if kind == "divergent":
        dp = np.where(t > 12, 3.0, 0.0)
    return verdict(t, tau, theta, wall, 20.0, dp, 3.0)


@pytest.mark.parametrize(
    "kind,expected",
    [
        ("steady", "stable"),
        ("decaying", "stable"),
        ("sustained", "sustained"),
        ("bouncing", "bouncing"),
        ("divergent", "divergent"),
    ],
)
def test_the_verdict_on_synthetic_series(kind: str, expected: str) -> None:
    v, pp, margins = _synthetic(kind)
    assert v == expected, (v, pp, margins)


def test_a_separation_within_a_count_and_50_ms_ends_no_contact() -> None:
    """The literal wall's first touch (the old map's "bouncing" mmt 0-2000 ms, tdpa 0-250 ms): one
    5 ms contact tick, then a 20 ms separation 53.7 urad deep (0.035 counts), then contact for good.
    Shallower than a count and shorter than 50 ms: one episode, stable, the separation reported."""
    t = np.arange(0.0, 30.0, DT)
    wall, count = 0.087, 2 * math.pi / 4096
    theta = np.where(t >= 10.0, wall + 1e-4, 0.0)
    theta[(t >= 10.005) & (t < 10.025)] = wall - 53.7e-6
    tau = np.where(theta > wall, 0.6, 0.0)
    v, _, m = verdict(t, tau, theta, wall, 20.0, np.zeros_like(t), 3.0, quantum_rad=count)
    assert v == "stable" and m["episodes"] == 1, m
    (sep,) = m["separations"]
    assert not sep["counted"] and abs(sep["duration_s"] - 0.02) < 1e-9
    assert abs(sep["depth_deg"] - math.degrees(53.7e-6)) < 1e-9
    theta[(t >= 10.005) & (t < 10.025)] = wall - 2 * count  # two counts deep: the rig saw it leave
    v, _, m = verdict(t, np.where(theta > wall, 0.6, 0.0), theta, wall, 20.0, np.zeros_like(t), 3.0, quantum_rad=count)
    assert v == "bouncing" and m["episodes"] == 2 and m["separations"][0]["counted"]


def test_the_verdict_checks_the_30_degree_bound_and_a_small_limit_cycle_is_stable() -> None:
    t = np.arange(0.0, 30.0, DT)
    theta = np.where(t > 10, 0.1, 0.0)
    small = np.where(t > 10, 0.6 + 0.075 * np.sin(2 * np.pi * 5 * t), 0.0)  # 0.15 N m p-p on 0.6: the SMC's own
    assert verdict(t, small, theta, 0.087, 20.0, np.zeros_like(t), 3.0)[0] == "stable"
    far = np.where(t > 12, math.radians(31.0), theta)
    assert verdict(t, small, far, 0.087, 20.0, np.zeros_like(t), 3.0)[0] == "divergent"


def test_jitter_and_loss_are_seeded_and_deterministic() -> None:
    a = run("tdpa", delay_s=0.25, loss=0.1, jitter_s=0.02, seed=3)
    b = run("tdpa", delay_s=0.25, loss=0.1, jitter_s=0.02, seed=3)
    c = run("tdpa", delay_s=0.25, loss=0.1, jitter_s=0.02, seed=4)
    for name in ("delta_p_bar", "theta_rad", "e_in_j", "w_j"):
        assert np.array_equal(a.slave[name], b.slave[name]) and np.array_equal(a.master[name], b.master[name])
    assert not np.array_equal(a.slave["delta_p_bar"], c.slave["delta_p_bar"])


def test_every_coupling_tracks_free_space_within_1_2_times_direct_at_zero_delay() -> None:
    l2 = {k: run(k, "free-space").metrics["l2_ms_deg"] for k in cp.COUPLINGS}
    print("free-space L2(theta_m - theta_s) at 0 ms [deg]: " + ", ".join(f"{k} {v:.3f}" for k, v in l2.items()))
    for k, v in l2.items():
        assert v <= 1.2 * l2["direct"], k


@pytest.mark.parametrize("kind", cp.COUPLINGS)
def test_no_coupling_diverges_on_the_literal_wall(kind: str) -> None:
    """The map's hardest corner with a short hold: 0 and 2000 ms on the stiff-literal wall."""
    for delay in (0.0, 2.0):
        m = run(kind, "contact-stiff-literal", delay_s=delay, hold_s=2.0).metrics
        print(
            f"{kind} stiff-literal {delay * 1e3:g} ms: {m['verdict']}, {m['contact_episodes']} episodes, "
            f"|dP| max {m['max_abs_delta_p_bar']:.2f} bar"
        )
        assert m["verdict"] != "divergent"


def test_mmt_holds_the_stiff_wall_at_two_seconds_with_the_force_the_operator_is_shown() -> None:
    """Issue 18's goals for the best coupling at 2000 ms, 27 s hold (the map has every cell)."""
    m = run("mmt", delay_s=2.0, hold_s=27.0).metrics
    tr, mg = m["transparency"], m["verdict_margins"]
    print(
        f"mmt stiff 2000 ms: {m['verdict']} (pp2/pp1 {mg['pp_ratio']:.2f}, pp2/bound {mg['pp_over_bound']:.2f}), "
        f"force error {tr['steady_force_error_pct']:.1f} %, peak {tr['peak_ratio']:.2f}, step "
        f"{tr['force_step_max_nm']:.3f} N m, felt {tr['k_felt_nm_rad']:.1f} / {tr['k_true_nm_rad']:.1f} N m/rad, "
        f"master {tr['master_offset_deg']:.3f} deg past the slave, fit {tr['model']}"
    )
    assert m["verdict"] == "stable" and m["contact_episodes"] == 1
    assert tr["steady_force_error_pct"] <= 10.0 and tr["peak_ratio"] <= 1.25
    assert tr["force_step_max_nm"] <= 0.05
    assert abs(tr["k_felt_nm_rad"] / tr["k_true_nm_rad"] - 1.0) <= 0.3
    assert abs(tr["master_offset_deg"]) <= 0.5
    assert tr["model"]["k_fit_nm_rad"] == pytest.approx(28.0, rel=0.3)  # the fitted wall, against the true 28


def test_tdpa_first_touch_is_directs() -> None:
    """The deadband is on tdpa's books, not on the force: the slave reaches the wall when and as fast
    as direct's (it hit 45 ms earlier at 3.8x the speed when the deadband zeroed the reflected force),
    and the master travels as far before the force is felt."""
    first = {}
    for kind in ("direct", "tdpa"):
        r = run(kind, "contact-stiff-literal")
        k = int(np.argmax(r.slave["theta_rad"] > r.wall_theta_rad))
        first[kind] = (r.slave["t_s"][k], r.slave["omega_rad_s"][k], r.metrics["transparency"]["onset_travel_deg"])
        print(
            f"{kind}: first contact {first[kind][0]:.3f} s at {first[kind][1]:.4f} rad/s, the master "
            f"{first[kind][2]:.3f} deg on until half the force is shown"
        )
    (t_d, w_d, trav_d), (t_t, w_t, trav_t) = first["direct"], first["tdpa"]
    assert t_t == pytest.approx(t_d, abs=DT / 2) and w_t == pytest.approx(w_d, rel=0.05)
    assert trav_t == pytest.approx(trav_d, abs=0.05)


#: Each of the wave's parameters at its schema's bounds, one at a time (filter_hz's open lower bound
#: as 1 mHz): no value the schema accepts diverges.
WAVE_CORNERS = [
    {},
    {"b_nms_rad": 2.0},
    {"b_nms_rad": 10.0},
    {"filter_hz": 1e-3},
    {"filter_hz": 100.0},
    {"drift_gain_per_s": 0.0},
    {"drift_gain_per_s": 100.0},
    {"max_offset_deg": 0.1},
    {"max_offset_deg": 20.0},
]


@pytest.mark.parametrize("delay_s", [0.0, 0.1])
def test_no_wave_parameter_the_schema_accepts_diverges(delay_s: float) -> None:
    for corner in WAVE_CORNERS:
        m = run("wave", delay_s=delay_s, wave=corner).metrics
        mg = m["verdict_margins"]
        print(
            f"wave {corner or 'defaults'} {delay_s * 1e3:g} ms: {m['verdict']}, largest angle "
            f"{mg['max_angle_deg']:.1f} deg, |dP| at its limit {mg['dp_at_limit_pct']:.0f} % of the hold"
        )
        assert m["verdict"] != "divergent", corner
        if not corner:
            assert m["verdict"] == "stable"


def test_a_wave_filter_at_half_the_control_rate_is_refused_at_that_rate() -> None:
    fast = cp.CouplingParams(kind="wave", wave=cp.WaveParams(filter_hz=100.0))
    ((key, why),) = cp.coupling_problems(fast, 0.005)
    assert key == "wave.filter_hz" and "100 Hz at 5 ms" in why
    assert cp.coupling_problems(fast, 0.001) == []  # fine at 1 kHz


@pytest.mark.parametrize("delay_s", [0.0, 0.1])
def test_every_coupling_tracks_the_held_master_within_1_2_times_direct(delay_s: float) -> None:
    """Free space with the hand on the master and the reflected force in its loop (free-space-held):
    L2(theta_m - theta_s) within 1.2x direct's at the same delay; the wave's damper costs effort."""
    runs = {k: run(k, "free-space-held", delay_s=delay_s).metrics for k in cp.COUPLINGS}
    for k, m in runs.items():
        tr = m["transparency"]
        print(
            f"{k} {delay_s * 1e3:g} ms: L2 {m['l2_ms_deg']:.3f} deg, effort {tr['effort_rms_nm']:.3f} N m, "
            f"shown {tr['shown_rms_nm']:.3f} N m RMS"
        )
        assert m["l2_ms_deg"] <= 1.2 * runs["direct"]["l2_ms_deg"], k


def test_switching_the_coupling_mid_contact_moves_nothing_faster() -> None:
    """Both stations switch direct -> mmt at one tick boundary in the middle of the hold."""
    cfg = apply(SimConfig(), {"scenario": "contact-stiff", "scenarios": {"hold_s": 6.0}})
    sim = Simulation(cfg)
    k_switch = int(round(16.0 / cfg.dt_s))
    try:
        while sim.k < sim.n:
            if sim.k == k_switch:
                new = cp.CouplingParams(kind="mmt")
                sim.master.set_coupling(new, sim.k * cfg.dt_s)
                sim.slave.set_coupling(new, sim.k * cfg.dt_s)
            sim.step()
        r = sim.result()
    finally:
        sim.close()
    for side in ("master", "slave"):
        dp = np.abs(np.diff(getattr(r, side)["delta_p_bar"]))
        before, after = dp[k_switch - 600 : k_switch].max(), dp[k_switch : k_switch + 600].max()
        print(f"{side}: largest delta P step {before:.3f} bar before the switch, {after:.3f} after")
        assert after <= before + 0.05
    assert not sim.master.coupling_mismatch and not sim.slave.coupling_mismatch
    assert r.metrics["contact_episodes"] == 1
