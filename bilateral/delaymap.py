"""The delay map: every coupling's verdict and transparency (docs/design.md, delay couplings,
the verdict rule and transparency).

Delays x walls x couplings, each a contact run with a long hold (27 s: a short hold hides a slowly
growing oscillation), plus every wall at 1000 ms with 10 % loss and 20 ms jitter, plus each
coupling's price in free space with the hand on the master (``free-space-held``, the reflected force
in the operator's loop) at 0 and 100 ms. Each cell is one lock-step simulation; :func:`cell` runs
one and returns its metrics only, so a caller can spread the cells over processes. :func:`relate`
then sets each run against ``direct`` at 0 ms (the slave's force with the same hand, the free-space
price), and :func:`best` names the best coupling per cell by the stated rule.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from .config import SimConfig, apply
from .coupling import COUPLINGS
from .simulator import simulate
from .transparency import relate as relate_force

DELAYS_MS = (0, 100, 250, 500, 1000, 2000)
WALLS = ("soft", "stiff", "soft-literal", "stiff-literal")
HOLD_S = 27.0
QUICK_HOLD_S = 3.0
IMPAIRED = {"delay_ms": 1000, "loss": 0.10, "jitter_ms": 20.0}
IMPAIRED_WALLS = WALLS
PRICE_SCENARIO = "free-space-held"
PRICE_DELAYS_MS = (0, 100)

KEYS = (
    "verdict",
    "verdict_margins",
    "transparency",
    "hold_pp_nm",
    "contact_episodes",
    "channel_energy_generated_j",
    "pc_dissipated_j",
    "drift_after_release_deg",
    "force_reflection_rms_nm",
    "max_abs_delta_p_bar",
    "l2_ms_deg",
)
#: The margins a map row keeps (the verdict's full margins list every separation).
MARGIN_KEYS = ("pp_ratio", "pp_over_bound", "dp_at_limit_pct", "max_angle_deg", "episodes")

#: What the operator is owed in contact (issue 18's targets): name -> (transparency key, test). On a
#: literal wall the stiffness the operator can feel is bounded by the master's Z-width, so there the
#: master's depth past the wall replaces the felt-stiffness test.
GOALS = {
    "force error <= 10 %": ("steady_force_error_pct", lambda x: x <= 10.0),
    "peak <= 1.25x": ("peak_ratio", lambda x: x <= 1.25),
    "one-tick change <= 0.05 N m": ("force_step_max_nm", lambda x: x <= 0.05),
    "slave force >= 0.95x direct": ("slave_force_ratio", lambda x: x >= 0.95),
    "master <= 0.5 deg past the slave": ("master_offset_deg", lambda x: abs(x) <= 0.5),
}
STIFFNESS_GOAL = "felt stiffness within 30 %"
LITERAL_GOAL = "master <= 0.3 deg past the wall"

#: How :func:`best` ranks the couplings of one cell, in words (printed with the table).
BEST_RULE = (
    "stable first (a coupling that is not stable is never best); among the stable ones, the most "
    "transparency goals met, then the smallest steady force error; none stable: none"
)


def goals(r: dict[str, Any]) -> dict[str, bool]:
    """Which of :data:`GOALS` a contact row meets (a figure that is missing meets none)."""
    t = r.get("transparency") or {}

    def ok(key: str, test: Any) -> bool:
        x = t.get(key)
        return isinstance(x, float) and math.isfinite(x) and bool(test(x))

    out = {name: ok(key, test) for name, (key, test) in GOALS.items()}
    if "literal" in r["scenario"]:
        out[LITERAL_GOAL] = ok("master_past_wall_deg", lambda x: abs(x) <= 0.3)
    else:
        kf, kt = t.get("k_felt_nm_rad"), t.get("k_true_nm_rad")
        out[STIFFNESS_GOAL] = (
            isinstance(kf, float)
            and isinstance(kt, float)
            and math.isfinite(kf / kt)
            and kt > 0.0
            and abs(kf / kt - 1.0) <= 0.3
        )
    return out


@dataclasses.dataclass(frozen=True)
class Cell:
    """One run of the map."""

    coupling: str
    scenario: str
    delay_ms: float
    loss: float = 0.0
    jitter_ms: float = 0.0
    hold_s: float = HOLD_S

    @property
    def label(self) -> str:
        extra = f" loss {self.loss * 100:g}% jitter {self.jitter_ms:g}ms" if self.loss or self.jitter_ms else ""
        return f"{self.coupling} {self.scenario} {self.delay_ms:g}ms{extra}"

    def config(self, base: SimConfig) -> SimConfig:
        d = self.delay_ms / 1e3
        over: dict[str, Any] = {
            "scenario": self.scenario,
            "coupling": {"kind": self.coupling},
            "link": {"m2s_delay_s": d, "s2m_delay_s": d, "loss": self.loss, "jitter_s": self.jitter_ms / 1e3},
        }
        if self.scenario.startswith("contact-"):
            over["scenarios"] = {"hold_s": self.hold_s}
        return apply(base, over)


def cells(
    quick: bool = False,
    couplings: tuple[str, ...] = COUPLINGS,
    walls: tuple[str, ...] = WALLS,
    delays_ms: tuple[float, ...] = DELAYS_MS,
) -> list[Cell]:
    """Every run of the map, in the order the tables list them (a test may take a corner of it)."""
    hold = QUICK_HOLD_S if quick else HOLD_S
    out = [Cell(c, f"contact-{w}", d, hold_s=hold) for c in couplings for w in walls for d in delays_ms]
    out += [
        Cell(c, f"contact-{w}", IMPAIRED["delay_ms"], IMPAIRED["loss"], IMPAIRED["jitter_ms"], hold)
        for c in couplings
        for w in walls
        if w in IMPAIRED_WALLS
    ]
    out += [Cell(c, PRICE_SCENARIO, d) for c in couplings for d in PRICE_DELAYS_MS]
    return out


def row(c: Cell, metrics: dict[str, Any]) -> dict[str, Any]:
    """A map row: the cell's coordinates and its metrics of :data:`KEYS` (margins trimmed)."""
    out = {**dataclasses.asdict(c), **{k: metrics.get(k) for k in KEYS}}
    if isinstance(out["verdict_margins"], dict):
        m = out["verdict_margins"]
        seps = m.get("separations", [])
        out["verdict_margins"] = {
            **{k: m[k] for k in MARGIN_KEYS if k in m},
            "separations": len(seps),
            "deepest_separation_deg": max((s["depth_deg"] for s in seps), default=0.0),
            "longest_separation_s": max((s["duration_s"] for s in seps), default=0.0),
        }
    return out


def cell(args: tuple[Cell, SimConfig]) -> dict[str, Any]:
    """Run one cell; its :func:`row` (picklable for a pool)."""
    c, base = args
    return row(c, simulate(c.config(base)).metrics)


def _key(r: dict[str, Any]) -> tuple[str, str, float, float]:
    return r["coupling"], r["scenario"], r["delay_ms"], r["loss"]


def relate(rows: list[dict[str, Any]]) -> None:
    """Set every row against ``direct``: in contact, the slave's wall force over direct's at 0 ms
    with the same hand and wall (``transparency.slave_force_ratio``); in free space, ``price``: each
    figure over direct's at the same delay (what the coupling costs beyond the delay itself)."""
    ref = {(r["scenario"], r["delay_ms"]): r for r in rows if r["coupling"] == "direct" and not r["loss"]}
    for r in rows:
        contact = r["scenario"].startswith("contact-")
        base = ref.get((r["scenario"], 0 if contact else r["delay_ms"]))
        tr, tb = r.get("transparency") or {}, (base or {}).get("transparency") or {}
        if base is None or not tr:
            continue
        if contact:
            relate_force(tr, tb)
        else:
            r["price"] = {k: tr[k] / tb[k] if tb.get(k) else math.nan for k in ("effort_rms_nm", "hand_lag_deg")}
            r["price"]["l2_ms_deg"] = r["l2_ms_deg"] / base["l2_ms_deg"] if base.get("l2_ms_deg") else math.nan


def best(rows: list[dict[str, Any]]) -> dict[tuple[str, float, float], dict[str, Any] | None]:
    """The best coupling per contact cell (scenario, delay, loss) by :data:`BEST_RULE`: its row, or
    None where no coupling is stable."""
    out: dict[tuple[str, float, float], dict[str, Any] | None] = {}
    for r in rows:
        if not r["scenario"].startswith("contact-"):
            continue
        k = (r["scenario"], r["delay_ms"], r["loss"])
        out.setdefault(k, None)
        if r.get("verdict") != "stable":
            continue
        cur = out[k]
        if cur is None or _rank(r) < _rank(cur):
            out[k] = r
    return out


def _rank(r: dict[str, Any]) -> tuple[int, float]:
    return -sum(goals(r).values()), _force_error(r)


def _force_error(r: dict[str, Any]) -> float:
    e = (r.get("transparency") or {}).get("steady_force_error_pct")
    return e if isinstance(e, float) and math.isfinite(e) else math.inf


VERDICT_CODES = {"stable": 0, "sustained": 1, "bouncing": 2, "divergent": 3}


def _f(x: Any, fmt: str = "{:.3g}") -> str:
    return fmt.format(x) if isinstance(x, (int, float)) and math.isfinite(x) else "–"


def render_markdown(rows: list[dict[str, Any]]) -> str:
    """The verdict table (pp2/pp1 beside each verdict), the best coupling per cell, every contact
    run's margins and transparency, and the free-space price."""
    by = {_key(r): r for r in rows}
    couplings = list(dict.fromkeys(r["coupling"] for r in rows))
    walls = [w for w in WALLS if any(r["scenario"] == f"contact-{w}" for r in rows)]
    delays = [d for d in DELAYS_MS if any(r["delay_ms"] == d and not r["loss"] for r in rows)]
    imp_d, imp_l = IMPAIRED["delay_ms"], IMPAIRED["loss"]

    def verdict(r: dict[str, Any] | None) -> str:
        if not r:
            return "–"
        return f"{r.get('verdict')} {_f((r.get('verdict_margins') or {}).get('pp_ratio'), '{:.2f}')}"

    head = " | ".join(f"{d} ms" for d in delays)
    lines = [
        "Verdict per cell, with the hold's pp₂/pp₁ (sustained at ≥ 0.8 with pp₂ above its bound)",
        "",
        f"| coupling | wall | {head} | 1000 ms, 10 % loss, 20 ms jitter |",
        "|---|---|" + "---|" * (len(delays) + 1),
    ]
    for c in couplings:
        for w in walls:
            scn = f"contact-{w}"
            vals = [verdict(by.get((c, scn, d, 0.0))) for d in delays]
            lines.append(f"| {c} | {w} | " + " | ".join(vals) + f" | {verdict(by.get((c, scn, imp_d, imp_l)))} |")
    top = best(rows)
    lines += [
        "",
        f"Best coupling per cell ({BEST_RULE}), with the goals it meets and its steady force error. "
        f"Goals: {'; '.join(GOALS)}; and {STIFFNESS_GOAL}, or on a literal wall {LITERAL_GOAL}",
        "",
        f"| wall | {head} | 1000 ms, 10 % loss, 20 ms jitter |",
        "|---|" + "---|" * (len(delays) + 1),
    ]
    for w in walls:
        scn = f"contact-{w}"
        vals = []
        for d, loss in [(d, 0.0) for d in delays] + [(imp_d, imp_l)]:
            if (scn, d, loss) not in top:
                vals.append("–")
                continue
            b = top[(scn, d, loss)]
            met = goals(b) if b else {}
            vals.append(
                "none stable"
                if b is None
                else f"{b['coupling']} ({sum(met.values())}/{len(met)}, {_f(_force_error(b), '{:.1f}')} %)"
            )
        lines.append(f"| {w} | " + " | ".join(vals) + " |")
    lines += [
        "",
        "Per contact run. Margins: pp₂/pp₁, pp₂ over its bound, |ΔP| at its limit [% of the hold], "
        "episodes, separations (deepest [deg] / longest [s]). Transparency (over the hold's second half): "
        "steady force error [%], shown-force peak over the true peak, the largest one-tick change of the "
        "shown force [N m], felt / true stiffness [N m/rad], master past the slave [deg], the slave's wall "
        "force over direct's at 0 ms, onset [s] and the master's travel meanwhile [deg], goals met",
        "",
        "| run | verdict | pp₂/pp₁ | pp₂/bound | ΔP lim % | ep | sep deep/long | force err % | peak | "
        "step | K felt / true | m−s | F/F₀ | onset / travel | goals |",
        "|---|---|---:|---:|---:|---:|---|---:|---:|---:|---|---:|---:|---|---:|",
    ]
    for r in rows:
        if not r["scenario"].startswith("contact-"):
            continue
        m, t = r.get("verdict_margins") or {}, r.get("transparency") or {}
        label = Cell(**{k: r[k] for k in ("coupling", "scenario", "delay_ms", "loss", "jitter_ms", "hold_s")}).label
        lines.append(
            f"| {label} | {r.get('verdict')} | {_f(m.get('pp_ratio'), '{:.2f}')}"
            f" | {_f(m.get('pp_over_bound'), '{:.2f}')}"
            f" | {_f(m.get('dp_at_limit_pct'), '{:.0f}')} | {m.get('episodes', '–')}"
            f" | {m.get('separations', 0)}: {_f(m.get('deepest_separation_deg'), '{:.4f}')} / "
            f"{_f(m.get('longest_separation_s'), '{:.3f}')}"
            f" | {_f(t.get('steady_force_error_pct'), '{:.1f}')} | {_f(t.get('peak_ratio'), '{:.2f}')}"
            f" | {_f(t.get('force_step_max_nm'), '{:.3f}')}"
            f" | {_f(t.get('k_felt_nm_rad'), '{:.0f}')} / {_f(t.get('k_true_nm_rad'), '{:.0f}')}"
            f" | {_f(t.get('master_offset_deg'), '{:.3f}')} | {_f(t.get('slave_force_ratio'), '{:.2f}')}"
            f" | {_f(t.get('onset_s'), '{:.2f}')} / {_f(t.get('onset_travel_deg'), '{:.2f}')}"
            f" | {sum(goals(r).values())}/{len(goals(r))} |"
        )
    price = [r for r in rows if r["scenario"] == PRICE_SCENARIO]
    if price:
        lines += [
            "",
            "Free-space price, the hand holding the master (free-space-held): L2(θm−θs) [deg], the "
            "operator's effort (the hand's torque on the master, RMS [N m]), the force shown where there is "
            "none (RMS [N m]); each with its ratio to direct at the same delay",
            "",
            "| coupling | delay | L2 | ×direct | effort | ×direct | shown |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for r in price:
            t, p = r.get("transparency") or {}, r.get("price") or {}
            lines.append(
                f"| {r['coupling']} | {r['delay_ms']:g} ms | {_f(r.get('l2_ms_deg'), '{:.3f}')} | "
                f"{_f(p.get('l2_ms_deg'), '{:.2f}')} | {_f(t.get('effort_rms_nm'), '{:.3f}')} | "
                f"{_f(p.get('effort_rms_nm'), '{:.2f}')} | {_f(t.get('shown_rms_nm'), '{:.3f}')} |"
            )
    return "\n".join(lines)
