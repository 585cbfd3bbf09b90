"""Writing runs to disk: one CSV of every channel per run, and PNG plots when matplotlib is there.

Lives in ``services`` because it does file I/O; the library hands it finished results.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from bilateral.record import ANGLE_FIELDS
from bilateral.simulator import SimResult

RAD2DEG = 180.0 / math.pi


def write_csv(result: SimResult, path: Path) -> None:
    """Both stations' records as CSV, one row per tick: ``master_<field>``, ``slave_<field>`` columns
    (the record's names; angles in degrees, their columns named ``..._deg``; a stiffness per radian,
    ``model_k_nm_rad``, keeps its name and unit)."""
    cols, header = [result.t], ["t_s"]
    for side, rec in (("master", result.master), ("slave", result.slave)):
        for name, v in rec.items():
            if name == "t_s":
                continue
            if name in ANGLE_FIELDS:
                cols.append(v * RAD2DEG)
                header.append(f"{side}_{name.removesuffix('_rad')}_deg")
            else:
                cols.append(v)
                header.append(f"{side}_{name}")
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=",".join(header), comments="", fmt="%.7g")


def write_plot(result: SimResult, path: Path, title: str) -> bool:
    """Angles, errors, torques and pressures of a run as one PNG; False if matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    m, s, t = result.master, result.slave, result.t
    th_d, th_m, th_s = m["theta_d_rad"] * RAD2DEG, m["theta_rad"] * RAD2DEG, s["theta_rad"] * RAD2DEG
    fig, ax = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    ax[0].plot(t, th_d, "k--", lw=1, label="θd")
    ax[0].plot(t, m["ref_rad"] * RAD2DEG, color="0.6", lw=1, label="θmf (master ref)")
    ax[0].plot(t, th_m, label="θm")
    ax[0].plot(t, th_s, label="θs")
    if result.wall_theta_rad is not None:
        ax[0].axhline(result.wall_theta_rad * RAD2DEG, color="r", lw=0.8, label="wall")
    ax[0].set_ylabel("angle [deg]")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(t, th_m - th_s, label="θm−θs")
    ax[1].plot(t, th_d - th_s, label="θd−θs")
    ax[1].set_ylabel("error [deg]")
    ax[1].legend(loc="upper right", fontsize=8)
    ax[2].plot(t, m["tau_hat_nm"], label="τ̂md")
    ax[2].plot(t, -s["tau_hat_nm"], label="−τ̂sd")
    ax[2].plot(t, m["tau_ext_nm"], "--", lw=0.8, label="τmd (true)")
    ax[2].plot(t, -s["tau_ext_nm"], "--", lw=0.8, label="−τsd (true)")
    ax[2].set_ylabel("torque [N m]")
    ax[2].legend(loc="upper right", fontsize=8)
    ax[3].plot(t, m["delta_p_bar"], label="ΔP master")
    ax[3].plot(t, s["delta_p_bar"], label="ΔP slave")
    ax[3].set_ylabel("ΔP [bar]")
    ax[3].set_xlabel("time [s]")
    ax[3].legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def write_recording(r: SimResult, path: Path) -> Path:
    """A finished run (simulated with ``keep_log``) as an MCAP recording."""
    from bilateral.params import as_dict
    from services.recording import write_simulation

    rows = {side: {k: v.tolist() for k, v in rec.items()} for side, rec in (("master", r.master), ("slave", r.slave))}
    return write_simulation(path, as_dict(r.config), r.config.dt_s, rows, r.logs, overwrite=True)  # an --out folder


def write_runs(results: dict[str, SimResult], out: Path) -> list[Path]:
    """CSV and (if possible) PNG for each labelled run; returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    plots_ok = True
    for label, r in results.items():
        stem = label.replace("/", "_")
        csv = out / f"{stem}.csv"
        write_csv(r, csv)
        written.append(csv)
        if r.logs:  # the run kept what replay needs: its recording too
            written.append(write_recording(r, out / f"{stem}.mcap"))
        if plots_ok:
            png = out / f"{stem}.png"
            plots_ok = write_plot(r, png, label)
            if plots_ok:
                written.append(png)
    if not plots_ok:
        print(
            "teleop: matplotlib is not installed, so no PNG plots were written (pip install 'bilateral-teleop[plots]')",
            file=sys.stderr,
        )
    return written


def _pyplot() -> Any:
    """matplotlib's pyplot on the file backend, or None (with the one line) without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no PNG (pip install '.[plots]')", file=sys.stderr)
        return None
    return plt


#: verdict colours: stable, sustained, bouncing, divergent, not run
_VERDICT_COLOURS = ["#2e7d32", "#f9a825", "#ef6c00", "#b71c1c", "#bdbdbd"]


def write_delay_map(rows: list[dict[str, Any]], path: Path) -> bool:
    """The delay map as a PNG heat map (one panel per wall, couplings x delays), each cell's verdict
    and its steady force error; False without matplotlib."""
    plt = _pyplot()
    if plt is None:
        return False
    from matplotlib.colors import ListedColormap

    from bilateral.delaymap import DELAYS_MS, VERDICT_CODES, WALLS

    couplings = list(dict.fromkeys(str(r["coupling"]) for r in rows))
    walls = [w for w in WALLS if any(r["scenario"] == f"contact-{w}" for r in rows)]
    cols = 2 if len(walls) > 2 else len(walls)
    nrows = -(-len(walls) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5.2 * cols, nrows * (0.7 * len(couplings) + 1.6)), squeeze=False)
    for ax in axes.flat[len(walls) :]:
        ax.axis("off")
    for ax, wall in zip(axes.flat, walls, strict=False):
        grid = np.full((len(couplings), len(DELAYS_MS)), 4.0)
        text = [["" for _ in DELAYS_MS] for _ in couplings]
        for r in rows:
            if r["scenario"] == f"contact-{wall}" and not r["loss"] and r["delay_ms"] in DELAYS_MS:
                i, j = couplings.index(str(r["coupling"])), DELAYS_MS.index(r["delay_ms"])
                grid[i, j] = VERDICT_CODES.get(str(r["verdict"]), 4)
                err = (r.get("transparency") or {}).get("steady_force_error_pct")
                shown = f"\n{err:.0f}%" if isinstance(err, float) and math.isfinite(err) else ""
                text[i][j] = "SsBD?"[int(grid[i, j])] + shown
        ax.imshow(grid, cmap=ListedColormap(_VERDICT_COLOURS), vmin=0, vmax=4, aspect="auto")
        for i in range(len(couplings)):
            for j in range(len(DELAYS_MS)):
                ax.text(j, i, text[i][j], ha="center", va="center", color="white", fontsize=8)
        ax.set_xticks(range(len(DELAYS_MS)), [f"{d}" for d in DELAYS_MS])
        ax.set_yticks(range(len(couplings)), couplings)
        ax.set_xlabel("one-way delay [ms]")
        ax.set_title(f"contact-{wall}, {rows[0].get('hold_s', 27):g} s hold")
    fig.suptitle("verdict (S stable, s sustained, B bouncing, D divergent) and steady force error")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def write_zwidth(rows: list[dict[str, Any]], path: Path) -> bool:
    """The master's Z-width as a PNG: rendered walls (K x B), each one's verdict and felt stiffness;
    False without matplotlib."""
    plt = _pyplot()
    if plt is None:
        return False
    from matplotlib.colors import ListedColormap

    from bilateral.delaymap import VERDICT_CODES

    ks = sorted({float(r["k_nm_rad"]) for r in rows})
    bs = sorted({float(r["b_nms_rad"]) for r in rows})
    grid = np.full((len(ks), len(bs)), 4.0)
    fig, ax = plt.subplots(figsize=(1.3 * len(bs) + 2.5, 0.5 * len(ks) + 1.8))
    for r in rows:
        i, j = ks.index(float(r["k_nm_rad"])), bs.index(float(r["b_nms_rad"]))
        grid[i, j] = VERDICT_CODES.get(str(r["verdict"]), 4)
        felt = r.get("k_felt_nm_rad")
        ax.text(
            j,
            i,
            "SsBD?"[int(grid[i, j])] + (f" {felt:.0f}" if isinstance(felt, float) and felt == felt else ""),
            ha="center",
            va="center",
            color="white",
            fontsize=8,
        )
    ax.imshow(grid, cmap=ListedColormap(_VERDICT_COLOURS), vmin=0, vmax=4, aspect="auto", origin="lower")
    ax.set_xticks(range(len(bs)), [f"{b:g}" for b in bs])
    ax.set_yticks(range(len(ks)), [f"{k:g}" for k in ks])
    ax.set_xlabel("rendered damping B [N m s/rad]")
    ax.set_ylabel("rendered stiffness K [N m/rad]")
    ax.set_title("Z-width of the master: verdict and felt stiffness [N m/rad]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True
