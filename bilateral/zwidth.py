"""The Z-width of the master station (Colgate & Brown 1994): which virtual walls it renders stably.

The master alone (its station, its simulated rig, the operator's hand pushing in with the stiff
contact scenario's push and a long hold) renders a fixed wall model (angle, stiffness K, damping B)
through the mmt coupling's own rendering, exactly as a slave's model would reach it. Each (K, B) is
judged by the verdict's rule on the rendered force and the master's angle. The stiffest stable K
bounds what any coupling can make the operator feel: a wall stiffer than that (the literal walls) is
rendered at that bound (``coupling.mmt.k_max_nm_rad``), and said so.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .config import SimConfig, apply
from .coupling import CODE
from .journal import perform
from .link import Received, SimClock
from .metrics import verdict
from .plant import simulated
from .record import Record
from .sample import Sample
from .simulator import make_station, simulated_plant
from .tick import Driver

STIFFNESS_NM_RAD = (10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0, 10000.0)
DAMPING_NMS_RAD = (0.0, 0.1, 0.3, 1.0, 2.0)
HOLD_S = 27.0
QUICK_HOLD_S = 3.0
WALL_DEG = 5.0


class _WallModel:
    """A link that delivers one fixed mmt wall model, fresh every tick (a slave that never lags)."""

    def __init__(self, theta_w: float, k_nm_rad: float, b_nms_rad: float) -> None:
        self.theta_w, self.k, self.b = theta_w, k_nm_rad, b_nms_rad
        self.seq = 0

    def poll(self, now_s: float) -> Received[Sample]:
        self.seq += 1
        model = Sample(
            self.seq,
            now_s,
            self.theta_w,
            0.0,
            0.0,
            -1,
            0.0,
            CODE["mmt"],
            model_theta_rad=self.theta_w,
            model_k_nm_rad=self.k,
            model_b_nms_rad=self.b,
            epoch=2,
            rx_ok=1,
        )
        return Received(model, now_s, now_s, 0.0)

    def send(self, sample: Sample, now_s: float) -> None:
        pass


def render(base: SimConfig, k_nm_rad: float, b_nms_rad: float, hold_s: float = HOLD_S) -> dict[str, Any]:
    """One wall (K, B) at 5 deg on the master alone; its verdict, margins and felt stiffness."""
    cfg = apply(
        base,
        {
            "scenario": "contact-stiff",
            "scenarios": {"hold_s": hold_s},
            "coupling": {"kind": "mmt", "mmt": {"k_max_nm_rad": max(k_nm_rad, 1.0), "b_max_nms_rad": b_nms_rad}},
        },
    )
    scn = cfg.resolve_scenario()
    dt = cfg.dt_s
    clock = SimClock()
    plant = simulated_plant("master", cfg, clock, dt)
    plant.connect()
    sim = simulated(plant)
    assert sim is not None and sim.world is not None
    sim.world.start(scn, "master")
    station = make_station("master", cfg, epoch=1)
    perform(station, "start_task", {"name": scn.name, "wall": None, "now_s": 0.0}, cfg.scenarios)
    station.prepare(dt)
    theta_w = math.radians(WALL_DEG)
    rec = Record()
    driver = Driver(station, plant, _WallModel(theta_w, k_nm_rad, b_nms_rad), rec)
    n = int(round(cfg.run_length_s() / dt))
    for k in range(n):
        t = k * dt
        clock.t_s = t
        driver.tick(k, t, dt)
    plant.close()
    r = rec.arrays()
    push = scn.intent
    down = push.down_s  # type: ignore[union-attr]
    shown, th = r["peer_tau_nm"], r["theta_rad"]
    v, pp, marg = verdict(
        r["t_s"],
        shown,
        th,
        theta_w,
        down,
        r["delta_p_bar"],
        cfg.nominal.dp_max_bar,
        quantum_rad=cfg.encoder_quantum("master"),
    )
    ts = r["t_s"]
    contact = th > theta_w
    h2 = np.zeros_like(ts, dtype=bool)
    if contact.any():
        t0 = float(ts[int(np.argmax(contact))])
        h2 = (ts >= 0.5 * (t0 + 1.0 + down)) & (ts < down)
    pen = float(np.mean(th[h2] - theta_w)) if h2.any() else math.nan
    force = float(np.mean(shown[h2])) if h2.any() else math.nan
    return {
        "k_nm_rad": k_nm_rad,
        "b_nms_rad": b_nms_rad,
        "verdict": v,
        "hold_pp_nm": pp,
        "margins": {
            k: marg[k]
            for k in ("pp_ratio", "pp_over_bound", "dp_at_limit_pct", "max_angle_deg", "episodes")
            if k in marg
        },
        "force_nm": force,
        "past_wall_deg": math.degrees(pen) if math.isfinite(pen) else math.nan,
        "k_felt_nm_rad": force / pen if pen > 0 else math.nan,
    }


def cell(args: tuple[float, float, SimConfig, float]) -> dict[str, Any]:
    """One (K, B) of the map (picklable for a pool)."""
    k, b, base, hold = args
    return render(base, k, b, hold)


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The stable region: per damping, the stiffest stable K (every softer one stable too), and
    overall; and the stiffest the operator felt a stable wall (``k_felt_max_nm_rad``: what the
    arm's own servo lets through, the bound a rendered literal wall is judged against)."""
    out: dict[str, Any] = {"by_damping": {}}
    for b in sorted({r["b_nms_rad"] for r in rows}):
        ks = sorted((r for r in rows if r["b_nms_rad"] == b), key=lambda r: r["k_nm_rad"])
        best = None
        for r in ks:
            if r["verdict"] != "stable":
                break
            best = r
        out["by_damping"][f"{b:g}"] = best["k_nm_rad"] if best else None
    stable = [v for v in out["by_damping"].values() if v is not None]
    out["k_max_stable_nm_rad"] = max(stable) if stable else None
    felt = [r["k_felt_nm_rad"] for r in rows if r["verdict"] == "stable" and math.isfinite(r["k_felt_nm_rad"])]
    out["k_felt_max_nm_rad"] = max(felt) if felt else None
    return out


def render_markdown(rows: list[dict[str, Any]]) -> str:
    """Verdict and felt stiffness per wall (K rows, B columns), and the summary's figures."""
    ks = sorted({r["k_nm_rad"] for r in rows})
    bs = sorted({r["b_nms_rad"] for r in rows})
    by = {(r["k_nm_rad"], r["b_nms_rad"]): r for r in rows}
    lines = [
        "Verdict and the stiffness the operator feels [N m/rad] (the rendered force over the master's "
        "angle past the wall), per rendered wall",
        "",
        "| K [N m/rad] | " + " | ".join(f"B {b:g}" for b in bs) + " |",
        "|---:|" + "---|" * len(bs),
    ]
    for k in ks:
        vals = []
        for b in bs:
            r = by.get((k, b))
            felt = r["k_felt_nm_rad"] if r else math.nan
            vals.append("–" if r is None else f"{r['verdict']} {felt:.0f}" if math.isfinite(felt) else r["verdict"])
        lines.append(f"| {k:g} | " + " | ".join(vals) + " |")
    s = summary(rows)
    lines += [
        "",
        f"Stiffest stable wall: {s['k_max_stable_nm_rad']} N m/rad (per damping: "
        + ", ".join(f"B {b}: {v}" for b, v in s["by_damping"].items())
        + "); stiffest felt: "
        + (f"{s['k_felt_max_nm_rad']:.0f} N m/rad" if s["k_felt_max_nm_rad"] else "none")
        + ".",
    ]
    return "\n".join(lines)
