"""The stability map of the delay couplings (docs/design.md, delay couplings and the verdict rule).

Delays x walls x couplings, each a contact run with a long hold (27 s: a short hold hides a slowly
growing oscillation), plus each coupling at 1000 ms with 10 % loss and 20 ms jitter, plus the
transparency price (free-space tracking and force reflection at 0 and 100 ms). Each cell is one
lock-step simulation; :func:`cell` runs one and returns its metrics only, so a caller can spread
the cells over processes.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from .config import SimConfig, apply
from .coupling import COUPLINGS
from .simulator import simulate

DELAYS_MS = (0, 100, 250, 500, 1000, 2000)
WALLS = ("soft", "stiff", "stiff-literal")
HOLD_S = 27.0
QUICK_HOLD_S = 3.0
IMPAIRED = {"delay_ms": 1000, "loss": 0.10, "jitter_ms": 20.0}
IMPAIRED_WALLS = ("stiff", "stiff-literal")
PRICE_DELAYS_MS = (0, 100)

KEYS = ("verdict", "hold_pp_nm", "contact_episodes", "channel_energy_generated_j", "pc_dissipated_j",
        "drift_after_release_deg", "force_reflection_rms_nm", "steady_force_error_pct", "max_abs_delta_p_bar",
        "l2_ms_deg")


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
        if self.scenario != "free-space":
            over["scenarios"] = {"hold_s": self.hold_s}
        return apply(base, over)


def cells(quick: bool = False, couplings: tuple[str, ...] = COUPLINGS) -> list[Cell]:
    """Every run of the map, in the order the table lists them."""
    hold = QUICK_HOLD_S if quick else HOLD_S
    out = [Cell(c, f"contact-{w}", d, hold_s=hold) for c in couplings for w in WALLS for d in DELAYS_MS]
    out += [Cell(c, f"contact-{w}", IMPAIRED["delay_ms"], IMPAIRED["loss"], IMPAIRED["jitter_ms"], hold)
            for c in couplings for w in IMPAIRED_WALLS]
    out += [Cell(c, "free-space", d) for c in couplings for d in PRICE_DELAYS_MS]
    return out


def cell(args: tuple[Cell, SimConfig]) -> dict[str, Any]:
    """Run one cell; its coordinates and the metrics of :data:`KEYS` (picklable for a pool)."""
    c, base = args
    m = simulate(c.config(base)).metrics
    return {**dataclasses.asdict(c), **{k: m.get(k) for k in KEYS}}


VERDICT_CODES = {"stable": 0, "sustained": 1, "bouncing": 2, "divergent": 3}


def render_markdown(rows: list[dict[str, Any]]) -> str:
    """The verdict table (coupling x wall rows, delay columns), the impaired runs and the price."""
    head = " | ".join(f"{d} ms" for d in DELAYS_MS)
    lines = [f"| coupling | wall | {head} | 1000 ms, 10 % loss, 20 ms jitter |",
             "|---|---|" + "---|" * (len(DELAYS_MS) + 1)]
    by = {(r["coupling"], r["scenario"], r["delay_ms"], r["loss"]): r for r in rows}
    couplings = list(dict.fromkeys(r["coupling"] for r in rows))
    for c in couplings:
        for w in WALLS:
            scn = f"contact-{w}"
            cellv = [by.get((c, scn, d, 0.0), {}).get("verdict", "") for d in DELAYS_MS]
            imp = by.get((c, scn, IMPAIRED["delay_ms"], IMPAIRED["loss"]), {}).get("verdict", "–")
            lines.append(f"| {c} | {w} | " + " | ".join(cellv) + f" | {imp} |")
    lines += ["", "Per cell (contact runs): hold peak-to-peak first/second half [N m], contact episodes, drift "
              "2 s after release [deg], steady force error [%], channel energy generated [mJ]", ""]
    lines += ["| run | verdict | pp [N m] | episodes | drift | force err % | E_gen mJ | PC mJ |",
              "|---|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        if r["scenario"] == "free-space":
            continue
        pp = r.get("hold_pp_nm") or [float("nan")] * 2
        fe = r.get("steady_force_error_pct")
        label = Cell(**{k: r[k] for k in ("coupling", "scenario", "delay_ms", "loss", "jitter_ms", "hold_s")}).label
        lines.append(f"| {label} | {r.get('verdict')} | {pp[0]:.3f} / {pp[1]:.3f} | {r['contact_episodes']} "
                     f"| {r['drift_after_release_deg']:.2f} | {fe if fe is None else f'{fe:.1f}'} "
                     f"| {r['channel_energy_generated_j'] * 1e3:.1f} | {r['pc_dissipated_j'] * 1e3:.1f} |")
    cols = " | ".join(f"L2 {d} ms | force {d} ms" for d in PRICE_DELAYS_MS)
    lines += ["", "Transparency price: free-space L2(θm−θs) [deg] and force-reflection error on the stiff wall "
              "[N m RMS]", "", f"| coupling | {cols} |", "|---|" + "---:|" * (2 * len(PRICE_DELAYS_MS))]
    for c in couplings:
        vals = []
        for d in PRICE_DELAYS_MS:
            fs = by.get((c, "free-space", d, 0.0), {})
            ct = by.get((c, "contact-stiff", d, 0.0), {})
            vals += [f"{fs.get('l2_ms_deg', math.nan):.3f}", f"{ct.get('force_reflection_rms_nm', math.nan):.3f}"]
        lines.append(f"| {c} | " + " | ".join(vals) + " |")
    return "\n".join(lines)
