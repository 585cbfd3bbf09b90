"""The paper's performance indices, computed from a run's true (unquantised) signals.

L2[e] = sqrt(integral(e^2 dt) / T) and e_max = max |e| in degrees (paper Table 3), for
theta_m - theta_s, theta_d - theta_s and theta_d - theta_m; each observer's RMSE against the true
external torque on each side; the transparency error tau_hat_md + tau_hat_sd; contact episodes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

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
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends)]


def compute(series: Mapping[str, np.ndarray], wall_theta_rad: float | None) -> dict[str, object]:
    """All metrics of one run.

    Args:
        series: Recorded channels (see :mod:`bilateral.simulator`).
        wall_theta_rad: Wall position, or None in free space.

    Returns:
        The metrics mapping documented in the README (degrees, N m).
    """
    th_d, th_m, th_s = series["theta_d"], series["theta_m"], series["theta_s"]
    out: dict[str, object] = {}
    for key, e in (("ms", th_m - th_s), ("ds", th_d - th_s), ("dm", th_d - th_m)):
        out[f"l2_{key}_deg"] = l2(e) * RAD2DEG
        out[f"emax_{key}_deg"] = emax(e) * RAD2DEG
    out["transparency_rms_nm"] = l2(series["tau_hat_md"] + series["tau_hat_sd"])
    observers: dict[str, dict[str, float]] = {}
    for name in OBSERVERS:
        observers[name] = {
            "rmse_slave_nm": l2(series[f"est_s_{name}"] - series["tau_sd"]),
            "rmse_master_nm": l2(series[f"est_m_{name}"] - series["tau_md"]),
        }
    out["observers"] = observers
    if wall_theta_rad is None:
        out["contact_episodes"] = 0
        out["contact_intervals_s"] = []
    else:
        intervals = contact_intervals(th_s > wall_theta_rad, series["t"])
        out["contact_episodes"] = len(intervals)
        out["contact_intervals_s"] = intervals
        mask = th_s > wall_theta_rad
        out["transparency_contact_rms_nm"] = l2((series["tau_hat_md"] + series["tau_hat_sd"])[mask])
        out["max_penetration_deg"] = float(np.max(th_s - wall_theta_rad, initial=0.0)) * RAD2DEG
    out["max_abs_delta_p_bar"] = max(emax(series["dp_m"]), emax(series["dp_s"]))
    return out
