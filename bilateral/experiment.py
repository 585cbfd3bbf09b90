"""The paper's comparisons: which runs, the published values, and an honest verdict on each claim.

``run_paper`` simulates the free-space comparison of Table 3 (PID / TSMC / FNTSMC+AFOB) and the
soft and stiff contact runs whose observers (NDO / RTOB / AFOB, side by side on the same data)
give the force-estimation comparison of Sec. IV-A. ``render_markdown`` prints the tables beside
the published figures; :class:`Claim` records what the paper asserts and whether the simulation
shows it. Nothing here is tuned toward the published numbers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from .config import SimConfig
from .simulator import SimResult, simulate

#: Paper Table 3 (degrees): controller -> index -> value.
PAPER_TABLE3 = {
    "pid": {"l2_ms_deg": 0.6496, "emax_ms_deg": 1.1178, "l2_ds_deg": 1.4042, "emax_ds_deg": 2.2428},
    "tsmc": {"l2_ms_deg": 0.3341, "emax_ms_deg": 0.6811, "l2_ds_deg": 0.7053, "emax_ds_deg": 1.5975},
    "fntsmc": {"l2_ms_deg": 0.1823, "emax_ms_deg": 0.3686, "l2_ds_deg": 0.4036, "emax_ds_deg": 0.8394},
}
#: Paper Sec. IV-A, Fig. 4(b): force-estimation RMSE in the interaction condition (unit not given).
PAPER_RMSE = {"ndo": 0.211, "rtob": 0.192, "afob": 0.076}
#: Paper Sec. IV-C: contact intervals [s].
PAPER_CONTACT = {"contact-soft": (12.0, 18.0), "contact-stiff": (13.0, 19.0)}

CONTROLLER_LABEL = {"pid": "PID", "tsmc": "TSMC", "fntsmc": "FNTSMC+AFOB"}
INDEX_LABEL = {
    "l2_ms_deg": "θm−θs  L2[e]",
    "emax_ms_deg": "θm−θs  e_max",
    "l2_ds_deg": "θd−θs  L2[e]",
    "emax_ds_deg": "θd−θs  e_max",
    "l2_dm_deg": "θd−θm  L2[e]",
    "emax_dm_deg": "θd−θm  e_max",
}


@dataclasses.dataclass
class Claim:
    """One statement of the paper and what the simulation shows."""

    text: str
    reproduced: bool
    evidence: str


@dataclasses.dataclass
class PaperRuns:
    """The runs of the paper experiment, by label."""

    free: dict[str, SimResult]
    contact: dict[str, SimResult]
    #: The free-space runs again with the slave's theta'_sd from the received omega_m.
    free_received: dict[str, SimResult] = dataclasses.field(default_factory=dict)


def paper_configs(base: SimConfig = SimConfig()) -> dict[str, SimConfig]:
    """Label -> configuration of every run the paper experiment makes."""
    out: dict[str, SimConfig] = {}
    for ctl in ("pid", "tsmc", "fntsmc"):
        side = {"controller": ctl, "observer": "afob"}
        out[f"free-space/{ctl}"] = base.replace(scenario="free-space", master=side, slave=side)
    for ctl in ("pid", "tsmc", "fntsmc"):
        side = {"controller": ctl, "observer": "afob"}
        out[f"free-space-received/{ctl}"] = base.replace(
            scenario="free-space", master=side, slave=side, reference_filter={"velocity": "received"}
        )
    side = {"controller": "fntsmc", "observer": "afob"}
    for scn in ("contact-soft", "contact-stiff"):
        out[scn] = base.replace(scenario=scn, master=side, slave=side)
    return out


def run_paper(
    base: SimConfig = SimConfig(),
    progress: Callable[[str, int, int, float], None] | None = None,
    keep_log: bool = False,
) -> PaperRuns:
    """Simulate every run; ``progress(label, index, count, fraction)`` reports as it goes."""
    configs = paper_configs(base)
    results: dict[str, SimResult] = {}
    for i, (label, cfg) in enumerate(configs.items()):
        cb = (lambda f, label=label, i=i: progress(label, i, len(configs), f)) if progress else None
        results[label] = simulate(cfg, progress=cb, keep_log=keep_log)
    free = {k.split("/")[1]: v for k, v in results.items() if k.startswith("free-space/")}
    received = {k.split("/")[1]: v for k, v in results.items() if k.startswith("free-space-received/")}
    contact = {k: v for k, v in results.items() if k.startswith("contact-")}
    return PaperRuns(free, contact, received)


def _hold_window(result: SimResult) -> np.ndarray:
    """Samples of the steady contact phase: in contact, after the push settled, before release."""
    t = result.t
    intervals = result.metrics["contact_intervals_s"]
    if not intervals:
        return np.zeros_like(t, dtype=bool)
    start, end = intervals[0][0], intervals[-1][1]
    return np.asarray((t > start + 1.5) & (t < end - 0.5))


def claims(runs: PaperRuns) -> list[Claim]:
    """Check the paper's claims against the simulated runs."""
    out: list[Claim] = []
    f = {k: r.metrics for k, r in runs.free.items()}
    for idx in ("l2_ms_deg", "emax_ms_deg", "l2_ds_deg", "emax_ds_deg"):
        vals = [f[c][idx] for c in ("pid", "tsmc", "fntsmc")]
        ok = vals[0] > vals[1] > vals[2]
        out.append(
            Claim(
                f"Table 3 ordering PID > TSMC > FNTSMC+AFOB for {INDEX_LABEL[idx].strip()}",
                ok,
                " > ".join(f"{v:.3f}" for v in vals)
                if ok
                else "simulated: "
                + ", ".join(
                    f"{CONTROLLER_LABEL[c]} {v:.3f}" for c, v in zip(("pid", "tsmc", "fntsmc"), vals, strict=True)
                ),
            )
        )
    for c in ("pid", "tsmc", "fntsmc"):
        ratios = [f[c][k] / PAPER_TABLE3[c][k] for k in PAPER_TABLE3[c]]
        ok = all(0.5 <= r <= 2.0 for r in ratios)
        out.append(
            Claim(
                f"{CONTROLLER_LABEL[c]} free-space errors within a factor 2 of Table 3",
                ok,
                "simulated / published = " + ", ".join(f"{r:.2f}" for r in ratios),
            )
        )
    for scn, r in runs.contact.items():
        obs = r.metrics["observers"]
        best = min(obs, key=lambda n: obs[n]["rmse_slave_nm"])
        out.append(
            Claim(
                f"AFOB has the smallest slave force-estimation RMSE ({scn})",
                best == "afob",
                ", ".join(f"{n.upper()} {obs[n]['rmse_slave_nm']:.4f}" for n in ("ndo", "rtob", "afob")) + " N m",
            )
        )
        intervals = r.metrics["contact_intervals_s"]
        lo, hi = PAPER_CONTACT[scn]
        if intervals:
            start, end = intervals[0][0], intervals[-1][1]
            ok = abs(start - lo) <= 0.5 and abs(end - hi) <= 0.5 and len(intervals) == 1
            ev = f"{len(intervals)} episode(s), {start:.2f} s to {end:.2f} s"
        else:
            ok, ev = False, "no contact"
        out.append(Claim(f"{scn}: one contact from about {lo:g} s to {hi:g} s", ok, ev))
        hold = _hold_window(r)
        if hold.any():
            err = float(np.mean(np.abs(r.master["tau_hat_nm"][hold] + r.slave["tau_hat_nm"][hold])))
            sd = float(np.mean(np.abs(r.slave["tau_hat_nm"][hold])))
            ok = err < 0.25 * sd
            ev = (
                f"mean |τ̂md+τ̂sd| = {err:.3f} N m against mean |τ̂sd| = {sd:.3f} N m while holding "
                f"(the impedance spring K_d θm accounts for the difference)"
            )
        else:
            ok, ev = False, "no steady contact phase"
        out.append(Claim(f"{scn}: τ̂md ≈ −τ̂sd in steady contact (sum small)", ok, ev))
    return out


def _cell(x: float) -> str:
    return f"{x:.4f}"


def render_markdown(runs: PaperRuns) -> str:
    """The comparison tables and claims as Markdown."""
    lines = ["## Table 3: free-space tracking (degrees), simulated beside published", ""]
    head = "| index | " + " | ".join(f"{CONTROLLER_LABEL[c]} sim | paper" for c in ("pid", "tsmc", "fntsmc")) + " |"
    lines += [head, "|---|" + "---:|---:|" * 3]
    for idx in ("l2_ms_deg", "emax_ms_deg", "l2_ds_deg", "emax_ds_deg", "l2_dm_deg", "emax_dm_deg"):
        cells = []
        for c in ("pid", "tsmc", "fntsmc"):
            paper = PAPER_TABLE3[c].get(idx)
            cells += [_cell(runs.free[c].metrics[idx]), _cell(paper) if paper is not None else "–"]
        lines.append(f"| {INDEX_LABEL[idx]} | " + " | ".join(cells) + " |")
    if runs.free_received:
        lines += [
            "",
            "## Free space with the slave's θ'sd from the received ω_m (option), beside the default "
            "(θ'sd from the reference filter), degrees",
            "",
        ]
        cols = " | ".join(f"{CONTROLLER_LABEL[c]} received | filter" for c in ("pid", "tsmc", "fntsmc"))
        lines += ["| index | " + cols + " |", "|---|" + "---:|---:|" * 3]
        for idx in ("l2_ms_deg", "emax_ms_deg", "l2_ds_deg", "emax_ds_deg"):
            cells = []
            for c in ("pid", "tsmc", "fntsmc"):
                cells += [_cell(runs.free_received[c].metrics[idx]), _cell(runs.free[c].metrics[idx])]
            lines.append(f"| {INDEX_LABEL[idx]} | " + " | ".join(cells) + " |")
    lines += ["", "## Force estimation: RMSE against the true external torque (N m), FNTSMC+AFOB loop", ""]
    lines += [
        "| observer | soft slave | soft master | stiff slave | stiff master | paper (Fig. 4b) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for n in ("ndo", "rtob", "afob"):
        cells = []
        for scn in ("contact-soft", "contact-stiff"):
            o = runs.contact[scn].metrics["observers"][n]
            cells += [_cell(o["rmse_slave_nm"]), _cell(o["rmse_master_nm"])]
        lines.append(f"| {n.upper()} | " + " | ".join(cells) + f" | {PAPER_RMSE[n]:.3f} |")
    lines += ["", "## Contact and recovery, FNTSMC+AFOB", ""]
    lines += [
        "| scenario | contact (s) | max penetration (deg) | θm−θs L2 (deg) | θm−θs e_max (deg) | "
        "transparency RMS (N m) | in contact (N m) |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for scn, r in runs.contact.items():
        m = r.metrics
        iv = ", ".join(f"{a:.2f}–{b:.2f}" for a, b in m["contact_intervals_s"]) or "none"
        lines.append(
            f"| {scn} | {iv} | {m['max_penetration_deg']:.3f} | {m['l2_ms_deg']:.4f} | "
            f"{m['emax_ms_deg']:.4f} | {m['transparency_rms_nm']:.4f} | "
            f"{m['transparency_contact_rms_nm']:.4f} |"
        )
    lines += ["", "## The paper's claims against this simulation", ""]
    for claim in claims(runs):
        mark = "reproduced" if claim.reproduced else "**NOT reproduced**"
        lines.append(f"- {claim.text}: {mark} ({claim.evidence})")
    lines += [
        "",
        "Notes: the paper's RMSE figures carry no unit or condition detail; ours are N m on the "
        "slave (wall) and master (operator) sides over the whole run. The slave tracks the received "
        "θm itself; zero delay is the ideal rig (the slave uses the master's sample of the same tick).",
    ]
    return "\n".join(lines) + "\n"


def as_json(runs: PaperRuns) -> dict[str, object]:
    """Machine-readable form of the experiment."""
    return {
        "table3": {
            c: {
                "simulated": {k: runs.free[c].metrics[k] for k in INDEX_LABEL},
                "simulated_received_velocity": {k: runs.free_received[c].metrics[k] for k in INDEX_LABEL}
                if c in runs.free_received
                else None,
                "paper": PAPER_TABLE3[c],
            }
            for c in ("pid", "tsmc", "fntsmc")
        },
        "force_estimation": {
            scn: {"simulated": r.metrics["observers"], "paper": PAPER_RMSE} for scn, r in runs.contact.items()
        },
        "contact": {scn: {k: v for k, v in r.metrics.items() if k != "observers"} for scn, r in runs.contact.items()},
        "claims": [dataclasses.asdict(c) for c in claims(runs)],
    }
