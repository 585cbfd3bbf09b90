"""The paper's performance indices, computed from a run's true (unquantised) signals.

L2[e] = sqrt(integral(e^2 dt) / T) and e_max = max |e| in degrees (paper Table 3), for
theta_m - theta_s, theta_d - theta_s and theta_d - theta_m; each observer's RMSE against the true
external torque on each side; the transparency error tau_hat_md + tau_hat_sd; contact episodes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .observers import OBSERVERS
from .transparency import episodes, margins, separations
from .transparency import free_space as transparency_free
from .transparency import measure as transparency_measure

RAD2DEG = 180.0 / math.pi


def l2(e: np.ndarray) -> float:
    """sqrt(mean(e^2)) on a uniform grid (= sqrt(int e^2 dt / T))."""
    return float(np.sqrt(np.mean(np.square(e)))) if e.size else math.nan


def emax(e: np.ndarray) -> float:
    """max |e|."""
    return float(np.max(np.abs(e))) if e.size else math.nan


def contact_intervals(in_contact: np.ndarray, t: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) times of each contiguous run of contact samples."""
    c = in_contact.astype(np.int8)
    edges = np.diff(np.concatenate(([0], c, [0])))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends, strict=True)]


def tracking(theta_d: np.ndarray, theta_m: np.ndarray, theta_s: np.ndarray) -> dict[str, float]:
    """L2[e] and e_max [deg] of theta_m - theta_s, theta_d - theta_s, theta_d - theta_m, on one time grid."""
    out: dict[str, float] = {}
    for key, e in (("ms", theta_m - theta_s), ("ds", theta_d - theta_s), ("dm", theta_d - theta_m)):
        out[f"l2_{key}_deg"] = l2(e) * RAD2DEG
        out[f"emax_{key}_deg"] = emax(e) * RAD2DEG
    return out


def on_grid(t: np.ndarray, t_other: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` (sampled at ``t_other``) at the times ``t``: the other station's record on this
    one's grid, for records of two stations ticking on their own clocks (same-host or aligned)."""
    return np.asarray(np.interp(t, t_other, values), dtype=float)


VERDICTS = ("stable", "sustained", "bouncing", "divergent")


def verdict(
    t: np.ndarray,
    tau_sd: np.ndarray,
    theta_s: np.ndarray,
    wall_theta_rad: float,
    down_s: float,
    delta_p: np.ndarray,
    dp_max_bar: float,
    theta_m: np.ndarray | None = None,
    quantum_rad: float = 0.0,
) -> tuple[str, list[float], dict[str, Any]]:
    """The verdict of a contact run (docs/design.md, delay couplings), the hold's peak-to-peak
    [first half, second half], and the margins of every test (:func:`bilateral.transparency.margins`).

    Over the hold window (first contact + 1 s until the operator's ramp-down at ``down_s``), split
    in halves, the peak-to-peak of the true slave torque ``tau_sd``; checked in order: divergent
    (|theta| > 30 deg, or |delta P| at its limit over 10 % of the hold), bouncing (more than one
    contact episode between first contact and the ramp-down, a separation counting only when
    deeper than one encoder count ``quantum_rad`` or longer than 50 ms), sustained (pp2/pp1 >= 0.8
    and pp2 > max(0.05 N m, half the hold's mean torque)), else stable. ``delta_p`` may be 2-D (one
    row per side); ``theta_m`` adds the master to the 30 deg check.
    """
    angles = [theta_s] if theta_m is None else [theta_s, theta_m]
    m = margins(t, tau_sd, theta_s, wall_theta_rad, down_s, delta_p, dp_max_bar, quantum_rad, angles)
    pp = m.get("pp_nm", [0.0, 0.0])
    if m["max_angle_deg"] > 30.0:
        return "divergent", [math.nan, math.nan], m
    if not m["episodes"]:
        return "stable", [0.0, 0.0], m  # never touched the wall
    if m["dp_at_limit_pct"] > 10.0:
        return "divergent", pp, m
    if m["episodes"] > 1:
        return "bouncing", pp, m
    t0 = float(t[int(np.argmax(theta_s > wall_theta_rad))])
    if not ((t >= t0 + 1.0) & (t < down_s)).any():
        return "stable", pp, m  # the push ended within a second of contact: nothing to judge beyond the above
    if pp[0] > 0.0 and m["pp_ratio"] >= 0.8 and pp[1] > m["pp_bound_nm"]:
        return "sustained", pp, m
    return "stable", pp, m


def _shift(x: np.ndarray, ticks: int) -> np.ndarray:
    """x(t - ticks*dt) on the same grid (the first values held)."""
    if ticks <= 0:
        return x
    return np.concatenate((np.full(min(ticks, x.size), x[0] if x.size else 0.0), x[:-ticks]))


def coupling_metrics(
    master: Mapping[str, np.ndarray],
    slave: Mapping[str, np.ndarray],
    wall_theta_rad: float | None,
    dt: float,
    delay_s: tuple[float, float],
    push: tuple[float, float] | None,
    dp_max_bar: float,
    quantum_rad: float = 0.0,
) -> dict[str, Any]:
    """The delay couplings' metrics (docs/design.md): verdict with its margins, hold p-p, channel
    energy, drift, force-reflection error, and the transparency (:mod:`bilateral.transparency`).

    Args:
        delay_s: (master -> slave, slave -> master) one-way delays.
        push: (ramp-down start, ramp length) of the operator's push, None without one.
        quantum_rad: The slave's encoder count (a shallower, shorter separation ends no contact).
    """
    d_f, d_b = (int(round(d / dt)) for d in delay_s)
    gen = (master["e_out_j"] + slave["e_out_j"]) - (master["e_in_j"] + slave["e_in_j"])
    out: dict[str, Any] = {
        "channel_energy_generated_j": max(0.0, float(np.max(gen, initial=0.0))),
        "pc_dissipated_j": float(master["pc_j"][-1] + slave["pc_j"][-1]) if gen.size else 0.0,
    }
    t = slave["t_s"]
    if wall_theta_rad is None or push is None:
        held = transparency_free(dict(master), dict(slave))
        if held:
            out["transparency"] = held
        return out
    down_s, ramp_s = push
    tau_sd = slave["tau_ext_nm"]
    v, pp, marg = verdict(
        t,
        tau_sd,
        slave["theta_rad"],
        wall_theta_rad,
        down_s,
        np.vstack((master["delta_p_bar"], slave["delta_p_bar"])),
        dp_max_bar,
        master["theta_rad"],
        quantum_rad,
    )
    out["verdict"] = v
    out["hold_pp_nm"] = pp
    out["verdict_margins"] = marg
    out["transparency"] = transparency_measure(dict(master), dict(slave), wall_theta_rad, down_s, ramp_s)
    k = int(np.searchsorted(t, down_s + ramp_s + 2.0))
    drift = np.abs(slave["theta_rad"] - _shift(master["theta_rad"], d_f))
    out["drift_after_release_deg"] = float(drift[min(k, drift.size - 1)]) * RAD2DEG if drift.size else math.nan
    contact_then = _shift((slave["theta_rad"] > wall_theta_rad).astype(float), d_b) > 0.5
    err = master["peer_tau_nm"] - _shift(slave["tau_hat_nm"], d_b)
    out["force_reflection_rms_nm"] = l2(err[contact_then]) if contact_then.any() else 0.0
    first = np.flatnonzero(slave["theta_rad"] > wall_theta_rad)
    if first.size:
        t0 = t[first[0]] + 1.0
        late = (t >= 0.5 * (t0 + down_s)) & (t < down_s)
        if late.any():
            shown = float(np.mean(master["peer_tau_nm"][late]))
            true = float(np.mean(tau_sd[late]))
            out["steady_force_error_pct"] = abs(shown - true) / abs(true) * 100.0 if true else math.nan
    return out


def compute(
    master: Mapping[str, np.ndarray],
    slave: Mapping[str, np.ndarray],
    wall_theta_rad: float | None,
    quantum_rad: float = 0.0,
) -> dict[str, Any]:
    """All metrics of one run, from both stations' records on a shared grid (the simulator's).

    Args:
        master: The master's record (:mod:`bilateral.record` fields).
        slave: The slave's record, tick for tick with the master's.
        wall_theta_rad: Wall position, or None in free space.

    Returns:
        The metrics mapping documented in the README (degrees, N m).
    """
    th_s = slave["theta_rad"]
    out: dict[str, Any] = dict(tracking(master["theta_d_rad"], master["theta_rad"], th_s))
    transparency = master["tau_hat_nm"] + slave["tau_hat_nm"]
    out["transparency_rms_nm"] = l2(transparency)
    out["observers"] = {
        name: {
            "rmse_slave_nm": l2(slave[f"est_{name}_nm"] - slave["tau_ext_nm"]),
            "rmse_master_nm": l2(master[f"est_{name}_nm"] - master["tau_ext_nm"]),
        }
        for name in OBSERVERS
    }
    if wall_theta_rad is None:
        out["contact_episodes"] = 0
        out["contact_intervals_s"] = []
    else:
        mask = th_s > wall_theta_rad
        intervals = contact_intervals(mask, slave["t_s"])
        t = slave["t_s"]
        seps = separations(t, th_s, wall_theta_rad, quantum_rad, float(t[0]) if t.size else 0.0, math.inf)
        out["contact_episodes"] = episodes(seps, bool(mask.any()))  # a separation within a count and 50 ms ends none
        out["contact_intervals_s"] = intervals
        out["transparency_contact_rms_nm"] = l2(transparency[mask])
        out["max_penetration_deg"] = float(np.max(th_s - wall_theta_rad, initial=0.0)) * RAD2DEG
    out["max_abs_delta_p_bar"] = max(emax(master["delta_p_bar"]), emax(slave["delta_p_bar"]))
    return out


class RunningErrors:
    """L2[e] and e_max of the paper's three errors, accumulated as data streams in (dashboard)."""

    KEYS = ("ms", "ds", "dm")

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Start over (a new scenario)."""
        self.sum = dict.fromkeys(self.KEYS, 0.0)
        self.max = dict.fromkeys(self.KEYS, 0.0)
        self.count = 0

    def add(self, theta_d: np.ndarray, theta_m: np.ndarray, theta_s: np.ndarray) -> None:
        """Fold in new samples on one grid (non-finite errors are skipped)."""
        for key, e in zip(self.KEYS, (theta_m - theta_s, theta_d - theta_s, theta_d - theta_m), strict=True):
            e = np.asarray(e, dtype=np.float64)
            e = e[np.isfinite(e)]
            if e.size:
                self.sum[key] += float(np.sum(e * e))
                self.max[key] = max(self.max[key], float(np.max(np.abs(e))))
        self.count += int(np.size(theta_m))

    def value(self) -> dict[str, float]:
        """The same keys as :func:`tracking` (NaN before any data)."""
        out: dict[str, float] = {}
        for key in self.KEYS:
            out[f"l2_{key}_deg"] = math.sqrt(self.sum[key] / self.count) * RAD2DEG if self.count else math.nan
            out[f"emax_{key}_deg"] = self.max[key] * RAD2DEG if self.count else math.nan
        return out
