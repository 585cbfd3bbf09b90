"""Validated, frozen parameter sets: the single source of defaults, bounds and units.

Every tunable number in the project is a field of a frozen dataclass built with :func:`param`,
which records the allowed range, the unit and a one-line reason next to the default. The base
class :class:`Params` checks every field at construction, so an invalid set can never exist:
the CLI, TOML files, and (later) the network's gain requests all go through the same check and
get the same message naming the field, the value and the allowed range.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, TypeVar

P = TypeVar("P", bound="Params")


class ConfigError(ValueError):
    """A parameter value or key that is not allowed; the message names key, value and range."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key
        self.reason = message

    def under(self, prefix: str) -> ConfigError:
        """The same error with its key prefixed by the enclosing section name."""
        return ConfigError(f"{prefix}.{self.key}" if prefix else self.key, self.reason)


def param(
    default: float,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    unit: str = "",
    doc: str = "",
    lo_open: bool = False,
    hi_open: bool = False,
    integer: bool = False,
    live: str = "",
) -> Any:
    """A numeric field with its range, unit and reason.

    Args:
        default: Default value.
        lo: Lower bound (inclusive unless ``lo_open``).
        hi: Upper bound (inclusive unless ``hi_open``).
        unit: Unit label, e.g. ``"N m"``.
        doc: One line saying why the value is what it is.
        lo_open: Exclude ``lo`` itself.
        hi_open: Exclude ``hi`` itself.
        integer: The value must be a whole number.
        live: The name it is changed by while a station runs (a run-time gain: ``teleop gains set
            NAME=...``, :data:`protocol.gains.GAINS`); empty for none.

    Returns:
        A ``dataclasses.field`` carrying the metadata.
    """
    meta = {
        "lo": lo,
        "hi": hi,
        "lo_open": lo_open,
        "hi_open": hi_open,
        "unit": unit,
        "doc": doc,
        "integer": integer,
        "live": live,
    }
    return dataclasses.field(default=default, metadata=meta)


def choice(default: str, options: tuple[str, ...], *, doc: str = "") -> Any:
    """A string field restricted to ``options``."""
    return dataclasses.field(default=default, metadata={"options": options, "doc": doc})


def range_text(meta: Mapping[str, Any]) -> str:
    """Human text for the allowed range of a numeric field, e.g. ``(0.5, 1)``."""
    lo, hi = meta["lo"], meta["hi"]
    left = "(" if meta["lo_open"] or lo == -math.inf else "["
    right = ")" if meta["hi_open"] or hi == math.inf else "]"

    def fmt(x: float) -> str:
        if x == math.inf:
            return "inf"
        if x == -math.inf:
            return "-inf"
        return f"{x:g}"

    kind = "integer in " if meta.get("integer") else ""
    return f"{kind}{left}{fmt(lo)}, {fmt(hi)}{right}"


def check_number(key: str, value: Any, meta: Mapping[str, Any]) -> float:
    """Validate one numeric value against its field metadata.

    Args:
        key: Name used in the error message.
        value: The candidate value.
        meta: The field metadata made by :func:`param`.

    Returns:
        The value as a float (or int for integer fields).

    Raises:
        ConfigError: Not a number, not finite, or out of range.
    """
    allowed = range_text(meta)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(key, f"{short(value)} is not a number (allowed {allowed})")
    x = float(value)
    if not math.isfinite(x):
        raise ConfigError(key, f"{short(value)} is not finite (allowed {allowed})")
    lo, hi = meta["lo"], meta["hi"]
    below = x <= lo if meta["lo_open"] else x < lo
    above = x >= hi if meta["hi_open"] else x > hi
    if below or above:
        raise ConfigError(key, f"{short(value)} is out of range (allowed {allowed})")
    if meta.get("integer"):
        if x != int(x):
            raise ConfigError(key, f"{short(value)} is not a whole number (allowed {allowed})")
        return int(x)
    return x


@dataclasses.dataclass(frozen=True)
class Params:
    """Base of every parameter set: validates all fields at construction."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if "options" in f.metadata:
                if value not in f.metadata["options"]:
                    options = ", ".join(f.metadata["options"])
                    raise ConfigError(f.name, f"{short(value)} is not one of: {options}")
            elif "lo" in f.metadata:
                object.__setattr__(self, f.name, check_number(f.name, value, f.metadata))
        self.check()

    def check(self) -> None:
        """Cross-field checks; subclasses override. Raise :class:`ConfigError`."""

    def replace(self: P, **changes: Any) -> P:
        """A validated copy with some fields changed (unknown names are rejected)."""
        return with_values(self, changes)

    @classmethod
    def schema(cls) -> dict[str, dict[str, Any]]:
        """Field name -> default, bounds, unit and doc, for CLIs and dashboards."""
        out: dict[str, dict[str, Any]] = {}
        for f in dataclasses.fields(cls):
            if "lo" in f.metadata or "options" in f.metadata:
                entry = {k: v for k, v in f.metadata.items()}
                entry["default"] = f.default
                out[f.name] = entry
        return out


def short(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters (an error quotes what it refused, not megabytes)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def with_values(params: P, values: Mapping[str, Any], prefix: str = "") -> P:
    """Apply a (possibly nested) mapping of new values to a parameter set.

    Nested parameter sets take nested mappings. Unknown keys, wrong types and out-of-range
    values raise :class:`ConfigError` with the dotted key; the original set is never changed.

    Args:
        params: The set to start from.
        values: Field name -> new value (or mapping, for a nested set).
        prefix: Dotted path of ``params`` itself, used in error messages.

    Returns:
        A new, validated parameter set.
    """
    if not isinstance(values, Mapping):
        raise ConfigError(prefix or "config", f"expected a table of values, got {short(values)}")
    fields = {f.name: f for f in dataclasses.fields(params)}
    changes: dict[str, Any] = {}
    for key, value in values.items():
        name = key.replace("-", "_")
        if name not in fields and name + "_" in fields:
            name += "_"  # `lambda` in files and CLIs is `lambda_` in Python
        path = f"{prefix}.{key}" if prefix else key
        if name not in fields:
            known = ", ".join(sorted(n.rstrip("_") for n in fields))
            raise ConfigError(path, f"unknown key (known: {known})")
        current = getattr(params, name)
        if isinstance(current, Params):
            if not isinstance(value, Mapping):
                raise ConfigError(path, f"expected a table of values, got {short(value)}")
            changes[name] = with_values(current, value, path)
        else:
            if isinstance(current, str) and not isinstance(value, str):
                raise ConfigError(path, f"expected a string, got {short(value)}")
            changes[name] = value
    try:
        return dataclasses.replace(params, **changes)
    except ConfigError as err:
        raise err.under(prefix) from None


def as_dict(params: Params) -> dict[str, Any]:
    """Nested plain-dict view of a parameter set (for JSON output and wire messages)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(params):
        value = getattr(params, f.name)
        out[f.name.rstrip("_")] = as_dict(value) if isinstance(value, Params) else value
    return out
