"""What a user types for durations and fractions, and what they are told back, in their units.

One rule for every command: a duration needs a unit (``80ms``, ``0.08s``) unless the flag names
its own (``--delay-ms 100``, ``--hold-s 27``, ``--duration 10``: seconds, as its help says), where a
unit is still welcome (``--delay-ms 0.1s``, ``--duration 500ms``); a fraction is written as a
percentage (``1%``), and an error speaks the units the user typed. A bare ``0`` is accepted for
both: zero is zero in any unit. Values that are valid but
probably not meant (jitter larger than the delay, a delay of seconds, heavy loss) pass with a
warning line. The bounds come from the configuration's own parameter sets, so the CLI and the
station that validates again can never disagree.
"""

from __future__ import annotations

import argparse
import re
from typing import Any

from bilateral.params import ConfigError, Params

_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_DURATION = re.compile(rf"^({_NUMBER})\s*(ms|s)$")
_PERCENT = re.compile(rf"^({_NUMBER})\s*%$")

#: CLI name -> LinkParams field, for the delay settings.
DELAY_FIELDS = {"m2s": "m2s_delay_s", "s2m": "s2m_delay_s", "jitter": "jitter_s"}


def within_ms(name: str, value_ms: float, params: type[Params] | None = None, field: str = "m2s_delay_s") -> float:
    """``value_ms`` checked against the bounds of a parameter in seconds (default: the link's), the
    error in milliseconds."""
    if params is None:
        from bilateral.config import LinkParams  # (the configuration loads when a value is checked)

        params = LinkParams
    meta = params.schema()[field]
    lo, hi = meta["lo"] * 1e3, meta["hi"] * 1e3
    if not lo <= value_ms <= hi:
        raise ConfigError(name, f"{value_ms:g} ms is out of range (allowed {lo:g} to {hi:g} ms)")
    return value_ms


def parse_duration_ms(name: str, text: str) -> float:
    """``80ms`` or ``0.08s`` -> 80.0 (milliseconds), checked against the link's bounds.

    Raises:
        ConfigError: No unit, not a number, negative, or out of range; the message names ``name``
            and speaks milliseconds.
    """
    t = text.strip().lower()
    if t in ("0", "0.0"):
        return 0.0
    m = _DURATION.match(t)
    if m is None:
        if re.fullmatch(_NUMBER, t):
            raise ConfigError(name, f"{text!r} needs a unit: {t}ms or {t}s")
        raise ConfigError(name, f"{text!r} is not a duration like 80ms or 0.08s")
    return check_ms(name, float(m.group(1)) * (1e3 if m.group(2) == "s" else 1.0), text)


def duration_in(unit: str) -> Any:
    """An argparse ``type`` for a flag that names its unit (``ms`` or ``s``): a bare number is in
    that unit, a number with a unit is converted to it; anything else is argparse's one line."""
    factor = {"ms": {"ms": 1.0, "s": 1e3}, "s": {"ms": 1e-3, "s": 1.0}}[unit]

    def parse(text: str) -> float:
        t = text.strip().lower()
        if re.fullmatch(_NUMBER, t):
            return float(t)
        m = _DURATION.match(t)
        if m is None:
            raise argparse.ArgumentTypeError(f"{text!r} is not a duration (a number of {unit}, or e.g. 80ms, 0.08s)")
        return float(m.group(1)) * factor[m.group(2)]

    parse.__name__ = f"duration in {unit}"
    return parse


def check_ms(name: str, value: float, typed: str | None = None) -> float:
    """A delay in milliseconds checked against the link's bounds, the error in milliseconds.

    ``typed`` is what the user wrote (for the negative case), else the value itself.
    """
    if value < 0:
        shown = typed if typed is not None else f"{value:g}"
        raise ConfigError(name, f"{shown} is negative; a delay is 0 ms or more")
    return within_ms(name, value, None, DELAY_FIELDS.get(name, "m2s_delay_s"))


def parse_percent(name: str, text: str) -> float:
    """``1%`` -> 0.01 (a fraction), in [0 %, 100 %].

    Raises:
        ConfigError: No ``%``, not a number, negative or above 100 %; the message speaks percent.
    """
    t = text.strip()
    if t in ("0", "0.0"):
        return 0.0
    m = _PERCENT.match(t)
    if m is None:
        if re.fullmatch(_NUMBER, t):
            meant = f"; {float(t) * 100:g}% if {t} was a fraction" if 0 < float(t) < 1 else ""
            raise ConfigError(name, f"{text!r} needs a % sign: {t}%{meant} (a fraction is written as a percentage)")
        raise ConfigError(name, f"{text!r} is not a percentage like 1%")
    pct = float(m.group(1))
    if pct < 0:
        raise ConfigError(name, f"{text} is negative; allowed 0% to 100%")
    if pct > 100:
        raise ConfigError(name, f"{text} is more than 100%")
    return pct / 100.0


def delay_warnings(
    m2s_ms: float | None, s2m_ms: float | None, jitter_ms: float | None, loss: float | None
) -> list[str]:
    """Lines for settings that are valid but probably not what the user meant."""
    out = []
    if jitter_ms is not None:
        for label, d in (("m2s", m2s_ms), ("s2m", s2m_ms)):
            if d is not None and jitter_ms > d:
                out.append(
                    f"warning: jitter {jitter_ms:g} ms is larger than the {label} delay {d:g} ms: "
                    "a sample cannot arrive before it was sent, so that direction's delay is "
                    f"skewed to 0-{d + jitter_ms:g} ms"
                )
    for label, d in (("m2s", m2s_ms), ("s2m", s2m_ms)):
        if d is not None and d > 2000.0:
            out.append(
                f"warning: {label} {d:g} ms is more than 2 s one way; the link watchdog waits "
                "that long plus its margin before it reports a loss"
            )
    if loss is not None and loss > 0.2:
        out.append(f"warning: loss {loss * 100:g}% drops more than one sample in five")
    return out


def fix_negative_values(argv: list[str], options: tuple[str, ...]) -> list[str]:
    """``--m2s -5ms`` -> ``--m2s=-5ms``, so the value reaches its parser instead of argparse's
    "expected one argument" (argparse only takes plain negative numbers as values)."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in options and i + 1 < len(argv) and re.match(r"^-[\d.]", argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out
