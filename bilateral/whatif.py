"""Counterfactual runs: a recorded operator through another coupling, delay, gains or wall.

The operator is what a recording cannot re-decide, so it is the input: the master's recorded hand
intent (the simulated operator's intended angle), or, where the rig had no simulated hand, the
master's recorded motion (a hand that would have held the master where it went). The run around it
(the recorded configuration with the changes applied, as long as the recording) is simulated again;
the recorded run and the counterfactual one are set side by side on the same measures the delay
map uses (:mod:`bilateral.delaymap`): the verdict with its margins, transparency, tracking.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from typing import Any

import numpy as np

from .config import SimConfig, apply, nested
from .plant import simulated
from .simulator import SimResult, Simulation


class RecordedIntent:
    """An intent from samples: linear between them (its slope as the rate), held outside them."""

    __slots__ = ("t", "th", "_n")

    def __init__(self, t_s: np.ndarray, theta_rad: np.ndarray) -> None:
        ok = np.isfinite(t_s) & np.isfinite(theta_rad)
        if ok.sum() < 2:
            raise ValueError("fewer than two finite samples of the operator")
        self.t = [float(x) for x in t_s[ok]]
        self.th = [float(x) for x in theta_rad[ok]]
        self._n = len(self.t)

    def __call__(self, t_s: float) -> tuple[float, float]:
        i = bisect.bisect_right(self.t, t_s)
        if i <= 0:
            return self.th[0], 0.0
        if i >= self._n:
            return self.th[-1], 0.0
        t0, t1, a, b = self.t[i - 1], self.t[i], self.th[i - 1], self.th[i]
        rate = (b - a) / (t1 - t0)
        return a + rate * (t_s - t0), rate


def operator_of(master: dict[str, np.ndarray]) -> tuple[RecordedIntent, str]:
    """The recorded operator as an intent, and what it was taken from."""
    t = master["t_s"] - master["t_s"][0]
    intent = master.get("intent_rad")
    if intent is not None and np.isfinite(intent).sum() >= 2:
        return RecordedIntent(t, intent), "the recorded hand intent"
    return RecordedIntent(t, master["theta_rad"]), "the recorded master motion (no simulated hand was recorded)"


#: Short names a person types (``coupling=mmt delay=500ms``) and the configuration keys they set.
SHORT = {
    "coupling": ("coupling.kind",),
    "delay": ("link.m2s_delay_s", "link.s2m_delay_s"),
    "m2s": ("link.m2s_delay_s",),
    "s2m": ("link.s2m_delay_s",),
    "jitter": ("link.jitter_s",),
    "loss": ("link.loss",),
    "wall": ("wall",),
    "controller": ("master.controller", "slave.controller"),
    "observer": ("master.observer", "slave.observer"),
}


def changes(values: dict[str, Any]) -> dict[str, Any]:
    """Nested configuration overrides from ``{name: value}``: a short name of :data:`SHORT` or a
    dotted configuration key (``slave.gains.fntsmc.lambda``, ``coupling.mmt.k_max_nm_rad``)."""
    return nested(values, SHORT)


def counterfactual(
    recorded: SimConfig, master: dict[str, np.ndarray], values: dict[str, Any]
) -> tuple[SimConfig, SimResult, str]:
    """Run ``recorded`` with ``values`` changed, the recorded operator on the master, as long as the
    recording; the configuration run, its result and where the operator came from.

    Raises:
        ConfigError: A change the configuration refuses (the key, the value and why).
        ValueError: No operator in the recording.
    """
    n = int(master["t_s"].size)
    cfg = apply(recorded, {**changes(values), "duration_s": n * recorded.dt_s})
    intent, source = operator_of(master)
    sim = Simulation(cfg)
    try:
        world = getattr(simulated(sim.master_plant), "world", None)
        if world is not None:
            scn = cfg.resolve_scenario()
            world.start(dataclasses.replace(scn, intent=intent), "master")
        return cfg, sim.run(), source
    finally:
        sim.close()


#: The rows of the side-by-side table: (label, metrics key, sub-key or None, format).
ROWS = (
    ("verdict", "verdict", None, "{}"),
    ("hold pp₂/pp₁", "verdict_margins", "pp_ratio", "{:.3g}"),
    ("\\|ΔP\\| at its limit [% of hold]", "verdict_margins", "dp_at_limit_pct", "{:.3g}"),
    ("contact episodes", "contact_episodes", None, "{}"),
    ("channel energy generated [J]", "channel_energy_generated_j", None, "{:.3g}"),
    ("steady force error [%]", "transparency", "steady_force_error_pct", "{:.3g}"),
    ("peak shown / true", "transparency", "peak_ratio", "{:.3g}"),
    ("largest one-tick force step [N m]", "transparency", "force_step_max_nm", "{:.3g}"),
    ("master − slave in contact [deg]", "transparency", "master_offset_deg", "{:.3g}"),
    ("force reflection RMS [N m]", "force_reflection_rms_nm", None, "{:.3g}"),
    ("L2 θm − θs [deg]", "l2_ms_deg", None, "{:.3g}"),
    ("largest \\|ΔP\\| [bar]", "max_abs_delta_p_bar", None, "{:.3g}"),
)


def value(metrics: dict[str, Any], key: str, sub: str | None) -> Any:
    v = metrics.get(key)
    if sub is not None:
        v = v.get(sub) if isinstance(v, dict) else None
    return v


def side_by_side(recorded: dict[str, Any], whatif: dict[str, Any], labels: tuple[str, str]) -> str:
    """A markdown table of the recorded and the counterfactual run's measures."""
    lines = [f"| | {labels[0]} | {labels[1]} |", "|---|---|---|"]
    for label, key, sub, fmt in ROWS:
        cells = []
        for m in (recorded, whatif):
            v = value(m, key, sub)
            ok = v is not None and not (isinstance(v, float) and not math.isfinite(v))
            cells.append(fmt.format(v) if ok else "–")
        lines.append(f"| {label} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines)
