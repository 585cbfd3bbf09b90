"""`teleop report FILE.mcap`: a recording as one self-contained HTML page (figures embedded as PNG,
no scripts, no server): θd/θm/θs, errors, estimated vs true torques, ΔP and pressures, RTT against the
configured delay, coupling energies, a timeline of events and requests, the metrics table and, for a
contact run, the verdict."""

from __future__ import annotations

import base64
import html
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from bilateral import metrics
from bilateral.environment import PushIntent
from bilateral.record import FIELDS
from services.recording import config_of, read

RAD2DEG = 180.0 / math.pi


def _arrays(states: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    return {k: np.array([math.nan if s.get(k) is None else float(s[k]) for s in states]) for k in FIELDS}


def _figure(plot: Any) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 3.2))
    plot(ax)
    ax.grid(alpha=0.3)
    ax.set_xlabel("t [s]")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def _table(rows: list[tuple[str, str]], head: tuple[str, str] = ("metric", "value")) -> str:
    body = "".join(f"<tr><td>{html.escape(a)}</td><td>{html.escape(b)}</td></tr>" for a, b in rows)
    return f"<table><tr><th>{head[0]}</th><th>{head[1]}</th></tr>{body}</table>"


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "–" if not math.isfinite(v) else f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v[:6]) + (", …" if len(v) > 6 else "") + "]"
    return str(v)


def build(path: str | Path) -> str:
    """The report page for the recording at ``path``."""
    msgs: dict[str, list[dict[str, Any]]] = {}
    log_s: dict[str, list[float]] = {}
    for topic, ns, msg in read(path):
        msgs.setdefault(topic, []).append(msg)
        if topic.endswith("/state"):
            log_s.setdefault(topic, []).append(ns * 1e-9)
    cfg = config_of(msgs)
    first = msgs["/config"][0]
    sides = [s for s in ("master", "slave") if msgs.get(f"/{s}/state")]
    if not sides:
        raise ValueError("holds no station state to report")
    rec = {s: _arrays(msgs[f"/{s}/state"]) for s in sides}
    # one time axis: each side's own clock, put on the recording's by the smallest offset seen
    t0 = min((min(v) for v in log_s.values()), default=0.0)
    tax = {}
    for s in sides:
        t_s, lg = rec[s]["t_s"], np.asarray(log_s[f"/{s}/state"])
        tax[s] = t_s + float(np.min(lg - t_s)) - t0 if first.get("mode") != "simulation" else t_s
    figs: list[tuple[str, str]] = []
    colors = {"master": "#1f77b4", "slave": "#d62728"}

    def angles(ax: Any) -> None:
        if "master" in rec:
            ax.plot(tax["master"], rec["master"]["theta_d_rad"] * RAD2DEG, color="#888", lw=1, label="θd")
        for s in sides:
            ax.plot(tax[s], rec[s]["theta_rad"] * RAD2DEG, color=colors[s], lw=1, label=f"θ{s[0]}")
        ax.set_ylabel("deg")

    figs.append(("Angles", _figure(angles)))
    if len(sides) == 2:
        th_s = np.interp(tax["master"], tax["slave"], rec["slave"]["theta_rad"])

        def errors(ax: Any) -> None:
            ax.plot(tax["master"], (rec["master"]["theta_rad"] - th_s) * RAD2DEG, lw=1, label="θm − θs")
            ax.plot(tax["master"], (rec["master"]["theta_d_rad"] - th_s) * RAD2DEG, lw=1, label="θd − θs")
            ax.set_ylabel("deg")

        figs.append(("Tracking errors", _figure(errors)))

    def torques(ax: Any) -> None:
        for s in sides:
            ax.plot(tax[s], rec[s]["tau_hat_nm"], color=colors[s], lw=1, label=f"τ̂{s[0]}d (estimated)")
            if np.isfinite(rec[s]["tau_ext_nm"]).any():
                ax.plot(
                    tax[s], rec[s]["tau_ext_nm"], color=colors[s], lw=1, ls="--", alpha=0.6, label=f"τ{s[0]}d (true)"
                )
        ax.set_ylabel("N m")

    figs.append(("Estimated and true external torques", _figure(torques)))

    def pressures(ax: Any) -> None:
        for s in sides:
            ax.plot(tax[s], rec[s]["delta_p_bar"], color=colors[s], lw=1, label=f"ΔP {s}")
            ax.plot(tax[s], rec[s]["p1_bar"], color=colors[s], lw=0.6, alpha=0.5, label=f"P1 {s}")
            ax.plot(tax[s], rec[s]["p2_bar"], color=colors[s], lw=0.6, alpha=0.3, label=f"P2 {s}")
        ax.set_ylabel("bar")

    figs.append(("Pressures", _figure(pressures)))
    delay_ms = (cfg.link.m2s_delay_s + cfg.link.s2m_delay_s) * 1e3

    def rtt(ax: Any) -> None:
        for s in sides:
            ax.plot(tax[s], rec[s]["rtt_s"] * 1e3, color=colors[s], lw=1, label=f"RTT at the {s}")
        ax.axhline(delay_ms, color="#888", ls=":", label="configured m2s + s2m (at start)")
        ax.set_ylabel("ms")

    figs.append(("Round trip against the configured delay", _figure(rtt)))

    def energy(ax: Any) -> None:
        for s in sides:
            ax.plot(tax[s], rec[s]["w_j"] * 1e3, color=colors[s], lw=1, label=f"W {s}")
            ax.plot(tax[s], rec[s]["pc_j"] * 1e3, color=colors[s], lw=1, ls="--", label=f"PC dissipated {s}")
        ax.set_ylabel("mJ")

    figs.append((f"Coupling energies ({cfg.coupling.kind})", _figure(energy)))
    # metrics
    rows: list[tuple[str, str]] = []
    margin_rows: list[tuple[str, str]] = []
    felt_rows: list[tuple[str, str]] = []
    if len(sides) == 2:
        m, sl = rec["master"], rec["slave"]
        if len(m["t_s"]) != len(sl["t_s"]):  # two clocks: the slave on the master's grid
            sl = {k: np.interp(tax["master"], tax["slave"], v) for k, v in sl.items()}
        scn = cfg.resolve_scenario()
        wall = math.radians(scn.wall.theta_w_deg) if scn.wall is not None else None
        quantum = cfg.encoder_quantum("slave")
        out = metrics.compute(m, sl, wall, quantum)
        push = (scn.intent.down_s, scn.intent.ramp_s) if isinstance(scn.intent, PushIntent) else None
        out.update(
            metrics.coupling_metrics(
                m,
                sl,
                wall,
                cfg.dt_s,
                (cfg.link.m2s_delay_s, cfg.link.s2m_delay_s),
                push,
                cfg.nominal.dp_max_bar,
                quantum,
            )
        )
        for k, v in out.items():
            if k in ("observers", "contact_intervals_s", "verdict_margins", "transparency"):
                continue
            rows.append((k, _fmt(v)))
        margins, felt = out.get("verdict_margins") or {}, dict(out.get("transparency") or {})
        model = felt.pop("model", None)
        seps = margins.get("separations", [])
        margin_rows = [(k, _fmt(v)) for k, v in margins.items() if k != "separations"]
        margin_rows += [
            (
                f"separation at {x['start_s']:.3f} s",
                f"{x['duration_s'] * 1e3:.0f} ms, {x['depth_deg']:.4f} deg deep: "
                + ("ends the contact" if x["counted"] else "within a count and 50 ms: counts for none"),
            )
            for x in seps[:20]
        ]
        if len(seps) > 20:
            margin_rows.append(("…", f"{len(seps) - 20} more separations"))
        felt_rows = [(k, _fmt(v)) for k, v in felt.items()]
        felt_rows += [(f"model: {k}", _fmt(v)) for k, v in (model or {}).items()]
    verdict = next((v for k, v in rows if k == "verdict"), None)
    events = [
        (e.get("t_s"), e.get("side", ""), e.get("kind", ""), str(e.get("detail", ""))) for e in msgs.get("/events", [])
    ]
    events += [
        (
            r.get("t_s"),
            r.get("side", ""),
            f"request {r.get('op')} ({'ok' if r.get('ok') else 'refused'})",
            f"{r.get('args')} from {r.get('from', '?')}" + (f": {r.get('error')}" if r.get("error") else ""),
        )
        for r in msgs.get("/requests", [])
    ]
    events.sort(key=lambda e: (e[0] is None, e[0] or 0.0))
    stats = msgs.get("/recorder", [{}])[-1]
    title = f"teleop recording {Path(path).name}"
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif;max-width:1000px;margin:1em auto;color:#222}"
        "table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 8px;"
        "font-size:13px;text-align:left}img{width:100%}.v{font-size:1.3em;font-weight:bold}</style>",
        f"</head><body><h1>{html.escape(title)}</h1>",
        _table(
            [
                ("mode", str(first.get("mode"))),
                ("sides", ", ".join(sides)),
                ("host", str(first.get("host"))),
                ("software", str(first.get("software_version"))),
                ("scenario", cfg.scenario),
                ("coupling", cfg.coupling.kind),
                ("delay m2s / s2m", f"{cfg.link.m2s_delay_s * 1e3:g} / {cfg.link.s2m_delay_s * 1e3:g} ms"),
                ("loss, jitter", f"{cfg.link.loss * 100:g} %, {cfg.link.jitter_s * 1e3:g} ms"),
                ("ticks", ", ".join(f"{s} {len(rec[s]['t_s'])}" for s in sides)),
                ("recorder drops", str(stats.get("dropped", "?"))),
            ],
            ("recording", ""),
        ),
    ]
    if verdict is not None:
        parts.append(f"<p class='v' id='verdict'>verdict: {html.escape(verdict)}</p>")
    for name, png in figs:
        parts.append(f"<h2>{html.escape(name)}</h2><img alt='{html.escape(name)}' src='data:image/png;base64,{png}'>")
    if rows:
        parts.append("<h2>Metrics</h2>" + _table(rows))
    if margin_rows:
        parts.append(
            "<h2 id='margins'>The verdict's margins</h2><p>How close each test of the verdict came "
            "(docs/design.md, the verdict rule).</p>" + _table(margin_rows)
        )
    if felt_rows:
        parts.append(
            "<h2 id='transparency'>What the operator feels</h2><p>Transparency (docs/design.md): the force "
            "shown against the true one over the hold's second half, stiffness, offsets, onset "
            "(N m, N m/rad, deg, s).</p>" + _table(felt_rows)
        )
    parts.append(
        "<h2>Timeline</h2><table><tr><th>t [s]</th><th>side</th><th>what</th><th>detail</th></tr>"
        + "".join(
            f"<tr><td>{'' if t is None else f'{t:.3f}'}</td><td>{html.escape(s)}</td><td>{html.escape(k)}</td>"
            f"<td>{html.escape(d[:300])}</td></tr>"
            for t, s, k, d in events
        )
        + "</table>"
    )
    parts.append("</body></html>")
    return "".join(parts)


def write(path: str | Path, out: str | Path | None = None) -> Path:
    """Write the report next to the recording (``.html``) or to ``out``."""
    target = Path(out) if out else Path(path).with_suffix(".html")
    target.write_text(build(path), encoding="utf-8")
    return target
