"""The run-time gain schema: which parameters can be changed while the stations run, by what name.

Every way of changing gains (``teleop gains set``, the dashboard, a script's query) uses these
names. Neither the names nor the *bounds, units and defaults* are written here: their single source
is the frozen parameter dataclasses of the control library (a field marked ``live`` is a run-time
gain), and a station ships them with every
``gains.show`` reply as :class:`FieldSpec` entries, so a dashboard can build its sliders without
importing the library and can never disagree with the station that validates the change.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from bilateral.station import ImpedanceParams, SideParams


def _live(params: type, path: str = "") -> dict[str, str]:
    """name -> dotted path of every field marked ``live`` (a run-time gain) under ``params``."""
    out: dict[str, str] = {}
    for f in dataclasses.fields(params):
        if dataclasses.is_dataclass(f.default):
            out.update(_live(type(f.default), f"{path}{f.name}."))
        elif f.metadata.get("live"):
            out[f.metadata["live"]] = path + f.name
    return out


def _group(path: str) -> str:
    """The dashboard folder of a gain: ``controller.<law>``, ``observer.<name>`` or ``impedance``."""
    head, _, rest = path.partition(".")
    if head == "gains":
        return f"controller.{rest.split('.')[0]}"
    if head == "observers":
        return f"observer.{rest.split('.')[0]}"
    return head


#: name -> (group, path inside the station's parameters), derived from the fields the control
#: library marks ``live`` (:func:`bilateral.params.param`); groups become dashboard folders.
GAINS: dict[str, tuple[str, str]] = {
    name: (_group(path), path) for name, path in {**_live(SideParams), **_live(ImpedanceParams, "impedance.")}.items()
}
#: The gains only the master has (its impedance filter, eq. 23).
MASTER_ONLY = frozenset(name for name, (group, _) in GAINS.items() if group == "impedance")


@dataclasses.dataclass(frozen=True)
class FieldSpec:
    """One settable gain as a station describes it (values from the library's dataclasses)."""

    name: str
    group: str
    value: float
    default: float
    lo: float
    hi: float
    lo_open: bool
    hi_open: bool
    unit: str
    doc: str

    def label(self) -> str:
        """``name [unit]`` for a slider or a table."""
        return f"{self.name} [{self.unit}]" if self.unit else self.name

    def admits(self, x: float) -> bool:
        """Whether ``x`` is inside the range (the station still has the final word)."""
        if not math.isfinite(x):
            return False
        lo_ok = x > self.lo if self.lo_open else x >= self.lo
        hi_ok = x < self.hi if self.hi_open else x <= self.hi
        return lo_ok and hi_ok

    def to_wire(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for k in ("lo", "hi"):
            if not math.isfinite(d[k]):
                d[k] = None
        return d

    @classmethod
    def from_wire(cls, d: Any) -> FieldSpec:
        """Decode one field of a ``gains.show`` reply, distrustfully.

        Raises:
            ValueError: Not a map, a field missing, or of the wrong type (the message says which).
        """
        if not isinstance(d, Mapping):
            raise ValueError(f"gain field is {type(d).__name__}, not a map")
        try:
            lo, hi = d.get("lo"), d.get("hi")
            out = cls(
                name=_text(d["name"]),
                group=_text(d["group"]),
                value=_number(d["value"]),
                default=_number(d["default"]),
                lo=-math.inf if lo is None else _number(lo),
                hi=math.inf if hi is None else _number(hi),
                lo_open=bool(d["lo_open"]),
                hi_open=bool(d["hi_open"]),
                unit=_text(d["unit"]),
                doc=_text(d["doc"]),
            )
        except KeyError as err:
            raise ValueError(f"gain field without {err.args[0]!r}") from None
        if out.name not in GAINS:
            raise ValueError(f"{out.name!r} is not a run-time gain")
        return out


def _text(x: Any) -> str:
    if not isinstance(x, str):
        raise ValueError(f"{x!r} is not text")
    return x


def _number(x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise ValueError(f"{x!r} is not a finite number")
    return float(x)


def parse_assignments(items: list[str]) -> dict[str, float]:
    """``["lambda=8", "rho1=10"]`` -> ``{"lambda": 8.0, "rho1": 10.0}``.

    Raises:
        ValueError: Not ``name=number``, or an unknown name (the message lists the known ones).
    """
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep:
            hint = f", like {name}=8" if name in GAINS else ""
            raise ValueError(f"{item!r} needs a value: name=value{hint}")
        if name not in GAINS:
            raise ValueError(f"{name!r} is not a run-time gain (known: {', '.join(GAINS)})")
        try:
            out[name] = float(value)
        except ValueError:
            raise ValueError(f"{name}: {value!r} is not a number") from None
    return out
