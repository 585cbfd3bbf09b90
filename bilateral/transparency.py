"""What the operator feels, measured from a contact run's record (docs/design.md, transparency).

"Stable" is half of what a coupling owes the operator; the other half is that what they feel is the
wall. Per contact run, over the hold (the verdict's window: first contact + 1 s to the operator's
ramp-down; h2 is its second half), with tau_shown the torque the coupling hands the master's
impedance filter (``master.peer_tau_nm``), tau_e the true wall torque on the slave and theta_w the
wall angle:

* steady force error |mean_h2 tau_shown - mean_h2 tau_e| / mean_h2 tau_e;
* peak ratio: the largest tau_shown over the largest tau_e, from first contact to the end of the
  ramp-down;
* force smoothness: the largest one-tick change of tau_shown from first contact to the ramp-down;
* felt stiffness mean_h2 tau_shown / mean_h2 (theta_m - theta_w) against the true one
  mean_h2 tau_e / mean_h2 (theta_s - theta_w);
* the master's offset past the slave mean_h2 (theta_m - theta_s), and past the wall;
* the slave's wall force, against ``direct`` at 0 ms with the same hand when that is given;
* onset: the time from first contact until tau_shown first reaches half the hold's true force, and
  the master's travel meanwhile.

Contact episodes follow the revised separation rule: a contact ends only at a separation deeper than
one encoder count (the rig cannot see less) or longer than 50 ms; every separation, counted or not,
is reported with its depth and duration.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

RAD2DEG = 180.0 / math.pi
#: A separation shorter than this (and shallower than a count) does not end a contact episode.
SEPARATION_S = 0.05


def separations(
    t: np.ndarray, theta_s: np.ndarray, theta_w: float, quantum_rad: float, t_from: float, t_to: float
) -> list[dict[str, Any]]:
    """Every gap in the slave's contact within [t_from, t_to), after the first contact there:
    ``start_s``, ``duration_s``, ``depth_deg`` (how far it left the wall) and ``counted`` (deeper
    than ``quantum_rad`` or longer than :data:`SEPARATION_S`: the contact episode ended)."""
    w = (t >= t_from) & (t < t_to)
    tt, pen = t[w], theta_s[w] - theta_w
    inside = pen > 0.0
    if not inside.any():
        return []
    start = int(np.argmax(inside))
    out = []
    k, n = start, inside.size
    while k < n:
        if inside[k]:
            k += 1
            continue
        j = k
        while j < n and not inside[j]:
            j += 1
        if j == n:
            break  # the run (or window) ends out of contact: no separation, an end
        dur = float(tt[j] - tt[k])
        depth = float(-np.min(pen[k:j]))
        out.append(
            {
                "start_s": float(tt[k]),
                "duration_s": dur,
                "depth_deg": depth * RAD2DEG,
                "counted": depth > quantum_rad or dur > SEPARATION_S,
            }
        )
        k = j
    return out


def episodes(seps: list[dict[str, Any]], touched: bool) -> int:
    """Contact episodes: one if it touched at all, plus each separation that counts."""
    return (1 + sum(1 for s in seps if s["counted"])) if touched else 0


def _mean(x: np.ndarray, m: np.ndarray) -> float:
    return float(np.mean(x[m])) if m.any() else math.nan


def measure(
    master: dict[str, np.ndarray], slave: dict[str, np.ndarray], theta_w: float, down_s: float, ramp_s: float
) -> dict[str, Any]:
    """The transparency of one contact run (the module's docstring); {} if it never touched. The
    slave's force against ``direct`` at 0 ms needs that run: :func:`relate` adds it."""
    t = slave["t_s"]
    th_s, th_m = slave["theta_rad"], master["theta_rad"]
    shown, te = master["peer_tau_nm"], slave["tau_ext_nm"]
    contact = th_s > theta_w
    if not contact.any():
        return {}
    k0 = int(np.argmax(contact))
    t0 = float(t[k0])
    hold = (t >= t0 + 1.0) & (t < down_s)
    h2 = hold & (t >= 0.5 * (t0 + 1.0 + down_s))
    push = (t >= t0) & (t < down_s + ramp_s)
    approach = (t >= t0) & (t < down_s)
    true = _mean(te, h2)
    out: dict[str, Any] = {
        "steady_force_error_pct": abs(_mean(shown, h2) - true) / true * 100.0 if true > 0.0 else math.nan,
        "peak_ratio": float(np.nanmax(shown[push]) / np.nanmax(te[push])) if np.nanmax(te[push]) > 0.0 else math.nan,
        "force_step_max_nm": float(np.nanmax(np.abs(np.diff(shown[approach])))) if approach.sum() > 1 else 0.0,
        "shown_force_nm": _mean(shown, h2),
        "true_force_nm": true,
        "k_felt_nm_rad": _mean(shown, h2) / _mean(th_m - theta_w, h2) if _mean(th_m - theta_w, h2) > 0 else math.nan,
        "k_true_nm_rad": true / _mean(th_s - theta_w, h2) if _mean(th_s - theta_w, h2) > 0 else math.nan,
        "master_offset_deg": _mean(th_m - th_s, h2) * RAD2DEG,
        "master_past_wall_deg": _mean(th_m - theta_w, h2) * RAD2DEG,
        "slave_force_ratio": None,
    }
    # onset: until the shown force first reaches half the hold's true force
    reached = np.flatnonzero((t >= t0) & (shown >= 0.5 * true)) if math.isfinite(true) else np.zeros(0, int)
    if reached.size:
        k1 = int(reached[0])
        out["onset_s"] = float(t[k1] - t0)
        out["onset_travel_deg"] = float(th_m[k1] - th_m[k0]) * RAD2DEG
    else:
        out["onset_s"] = out["onset_travel_deg"] = math.nan
    if "model_k_nm_rad" in slave and np.any(slave["model_k_nm_rad"][h2] != 0.0):
        fitted = h2 & (slave["model_k_nm_rad"] != 0.0)
        rendered = h2 & (master["model_k_nm_rad"] != 0.0)
        out["model"] = {
            "k_fit_nm_rad": _mean(np.abs(slave["model_k_nm_rad"]), fitted),
            "theta_w_fit_deg": _mean(slave["model_theta_rad"], fitted) * RAD2DEG,
            "k_rendered_nm_rad": _mean(np.abs(master["model_k_nm_rad"]), rendered),
            "theta_w_rendered_deg": _mean(master["model_theta_rad"], rendered) * RAD2DEG,
            "theta_w_true_deg": theta_w * RAD2DEG,
        }
        # the stiffness felt against the wall the master renders (where it believes the wall is):
        # on a literal wall the gap to k_felt is the wall's angle, known to the slave's encoder count
        past = _mean(th_m - master["model_theta_rad"], rendered)
        out["model"]["k_felt_rendered_nm_rad"] = _mean(shown, rendered) / past if past > 0 else math.nan
    return out


def relate(transparency: dict[str, Any], reference: dict[str, Any]) -> None:
    """Add ``slave_force_ratio``: this run's true hold force over ``reference``'s (the
    transparency of ``direct`` at 0 ms with the same hand and wall, :func:`reference_overrides`)."""
    ref = reference.get("true_force_nm")
    true = transparency.get("true_force_nm")
    if isinstance(ref, float) and isinstance(true, float) and ref > 0.0 and math.isfinite(true):
        transparency["slave_force_ratio"] = true / ref


#: What turns a run's configuration into its reference for :func:`relate`: the same hand and wall,
#: the paper's coupling, no delay, no loss.
REFERENCE_OVERRIDES = {
    "coupling": {"kind": "direct"},
    "link": {"m2s_delay_s": 0.0, "s2m_delay_s": 0.0, "loss": 0.0, "jitter_s": 0.0},
}


def free_space(master: dict[str, np.ndarray], slave: dict[str, np.ndarray]) -> dict[str, Any]:
    """A coupling's price in free space with the hand on the master (``free-space-held``): the
    force shown to the operator where there is none to show, the operator's effort (the hand's
    torque on the master) and how far the master lags the hand, RMS over the run; {} without a
    hand (the scripted master of ``free-space``)."""
    intent = master.get("intent_rad")
    if intent is None or not np.isfinite(intent).any():
        return {}
    ok = np.isfinite(intent)

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.square(x[ok]))))

    return {
        "shown_rms_nm": rms(master["peer_tau_nm"]),
        "effort_rms_nm": rms(master["tau_ext_nm"]),
        "hand_lag_deg": rms(master["theta_rad"] - intent) * RAD2DEG,
    }


def margins(
    t: np.ndarray,
    tau_sd: np.ndarray,
    theta_s: np.ndarray,
    theta_w: float,
    down_s: float,
    delta_p: np.ndarray,
    dp_max_bar: float,
    quantum_rad: float,
    angles: list[np.ndarray],
) -> dict[str, Any]:
    """How close each of the verdict's tests came (docs/design.md, the verdict): the hold's
    peak-to-peak ratio and its bound, |delta P| at its limit, the largest angle, and every separation."""
    contact = theta_s > theta_w
    out: dict[str, Any] = {"max_angle_deg": max(float(np.max(np.abs(a), initial=0.0)) for a in angles) * RAD2DEG}
    if not contact.any():
        return {**out, "separations": [], "episodes": 0}
    t0 = float(t[int(np.argmax(contact))])
    hold = (t >= t0 + 1.0) & (t < down_s)
    mid = 0.5 * (t0 + 1.0 + down_s)
    pp = [float(np.ptp(tau_sd[h])) if h.any() else 0.0 for h in (hold & (t < mid), hold & (t >= mid))]
    mean = float(np.mean(np.abs(tau_sd[hold]))) if hold.any() else 0.0
    bound = max(0.05, 0.5 * mean)
    dp = np.atleast_2d(np.abs(delta_p))
    seps = separations(t, theta_s, theta_w, quantum_rad, t0, down_s)
    out.update(
        {
            "pp_nm": pp,
            "pp_ratio": pp[1] / pp[0] if pp[0] > 0.0 else math.nan,
            "pp_bound_nm": bound,
            "pp_over_bound": pp[1] / bound,
            "dp_at_limit_pct": max(float(np.mean(row[hold] >= 0.999 * dp_max_bar)) * 100.0 for row in dp)
            if hold.any()
            else 0.0,
            "separations": seps,
            "episodes": episodes(seps, True),
        }
    )
    return out
