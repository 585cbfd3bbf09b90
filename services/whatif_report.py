"""`teleop replay FILE --what-if k=v ...`: the recorded run beside its counterfactual (a report)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from bilateral.params import ConfigError
from services.units import parse_duration_ms, parse_percent

#: Values a person types with a unit: duration (to seconds) or percent (to a fraction).
_DURATIONS = ("delay", "m2s", "s2m", "jitter")


def parse(items: list[str]) -> dict[str, Any]:
    """``["coupling=mmt", "delay=500ms"]`` -> ``{"coupling": "mmt", "delay": 0.5}`` (SI).

    Raises:
        ConfigError: Not ``name=value``, or a value without its unit (the message says which).
    """
    out: dict[str, Any] = {}
    for item in items:
        name, eq, text = item.partition("=")
        name = name.strip()
        if not eq or not name or not text.strip():
            raise ConfigError("what-if", f"{item!r} is not name=value (e.g. coupling=mmt delay=500ms)")
        if name in _DURATIONS:
            out[name] = parse_duration_ms(name, text) / 1e3
        elif name == "loss":
            out[name] = parse_percent(name, text)
        else:
            try:
                out[name] = float(text)
            except ValueError:
                out[name] = text.strip()
    return out


def run(path: str, items: list[str], report: str | None = None) -> tuple[str, dict[str, Any]]:
    """The side-by-side report (markdown) and its figures; the report is written to ``report``
    (default ``<FILE>.whatif.md``)."""
    from bilateral.simulator import SimResult
    from bilateral.whatif import counterfactual, side_by_side
    from services.export import Recording
    from services.recording.reader import config_of, read

    values = parse(items)
    recorded_cfg = config_of({"/config": [m for _, _, m in read(path, {"/config"})]})  # the states: below
    rec = Recording(path)
    if rec.sides != ["master", "slave"]:
        raise ValueError("a what-if needs both stations' state (a one-station recording holds half a run)")
    cols = {s: {k: v for k, v in rec.columns[s].items() if k != "tick"} for s in rec.sides}
    scn = recorded_cfg.resolve_scenario()
    wall = None
    if scn.wall is not None:
        from bilateral.environment import Wall

        wall = Wall(scn.wall).theta_w
    recorded = SimResult(recorded_cfg, cols["master"], cols["slave"], wall)
    cfg, result, source = counterfactual(recorded_cfg, cols["master"], values)
    change = " ".join(items)
    text = "\n".join(
        [
            f"# What if: {change}",
            "",
            f"Recording `{Path(path).name}`: scenario {recorded_cfg.scenario}, coupling {recorded_cfg.coupling.kind}, "
            f"delay m2s {recorded_cfg.link.m2s_delay_s * 1e3:g} ms / s2m {recorded_cfg.link.s2m_delay_s * 1e3:g} ms, "
            f"{cols['master']['t_s'].size} ticks. Counterfactual: coupling {cfg.coupling.kind}, delay m2s "
            f"{cfg.link.m2s_delay_s * 1e3:g} ms / s2m {cfg.link.s2m_delay_s * 1e3:g} ms, jitter "
            f"{cfg.link.jitter_s * 1e3:g} ms, loss {cfg.link.loss * 100:g} %, wall {cfg.wall}; the operator is "
            f"{source}.",
            "",
            side_by_side(recorded.metrics, result.metrics, ("recorded", "what if")),
            "",
        ]
    )
    out = Path(report) if report else Path(path).with_suffix(".whatif.md")
    out.write_text(text)
    figures = {
        "recorded": {k: recorded.metrics.get(k) for k in ("verdict", "transparency", "l2_ms_deg")},
        "what_if": {k: result.metrics.get(k) for k in ("verdict", "transparency", "l2_ms_deg")},
        "changes": values,
        "operator": source,
        "report": str(out),
    }
    return text, figures
