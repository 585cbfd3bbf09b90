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


def compute(master: Mapping[str, np.ndarray], slave: Mapping[str, np.ndarray],
            wall_theta_rad: float | None) -> dict[str, Any]:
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
        name: {"rmse_slave_nm": l2(slave[f"est_{name}_nm"] - slave["tau_ext_nm"]),
               "rmse_master_nm": l2(master[f"est_{name}_nm"] - master["tau_ext_nm"])}
        for name in OBSERVERS
    }
    if wall_theta_rad is None:
        out["contact_episodes"] = 0
        out["contact_intervals_s"] = []
    else:
        mask = th_s > wall_theta_rad
        intervals = contact_intervals(mask, slave["t_s"])
        out["contact_episodes"] = len(intervals)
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
