"""Control requests to a station: pure validation into typed changes.

A handler runs on the control thread and reads only a :class:`StationView` (the running
configuration and what the status says). It validates its request against it and either answers
at once (a read, a rejection naming the field and the reason: nothing changed) or returns one
complete, typed :data:`Change`. The runtime hands a change to its loop, which applies it at a tick
boundary (:meth:`services.station.StationRuntime.apply`): journaled operations on the station, one
new running configuration, an event. Nothing here touches the station.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, Protocol, cast

from bilateral.config import LinkParams, SimConfig
from bilateral.coupling import COUPLING_STABILITY, COUPLINGS, CouplingParams, coupling_problems
from bilateral.environment import WALL_PRESETS
from bilateral.observers import AFOB_STABILITY
from bilateral.params import ConfigError, Params, with_values
from bilateral.scenarios import SCENARIOS
from bilateral.station import ImpedanceParams, SideParams, side_problems
from protocol.gains import GAINS, MASTER_ONLY, FieldSpec
from protocol.messages import HAND_RANGE_DEG, Reply, Request

Args = dict[str, Any]


@dataclasses.dataclass(frozen=True)
class SetSide:
    """New laws, gains or impedance (``gains.set``, ``select``); ``event`` and ``detail`` say which."""

    side: SideParams
    impedance: ImpedanceParams | None
    event: str
    detail: dict[str, Any]


@dataclasses.dataclass(frozen=True)
class SetLink:
    """A new network emulation (``delay.set``)."""

    link: LinkParams


@dataclasses.dataclass(frozen=True)
class StartScenario:
    """A scenario starts (``scenario.start``; ``scenario.stop`` and ``safe`` start ``manual``)."""

    name: str
    wall: str | None


@dataclasses.dataclass(frozen=True)
class SetCoupling:
    """Another coupling or its parameters (``coupling.set``)."""

    params: CouplingParams


@dataclasses.dataclass(frozen=True)
class MoveHand:
    """The simulated operator's intended angle (``hand``)."""

    angle_rad: float


@dataclasses.dataclass(frozen=True)
class Arm:
    """Couple the arms once aligned (``arm``; :mod:`bilateral.arming`)."""


@dataclasses.dataclass(frozen=True)
class Disarm:
    """Uncouple the arms now (``disarm``, and ``safe``), for ``why``."""

    why: str


Change = SetSide | SetLink | StartScenario | SetCoupling | MoveHand | Arm | Disarm | tuple["Change", ...]


class StationView(Protocol):
    """What a request handler may read of its station (the runtime implements it)."""

    side: str
    rig: str
    period_s: float
    config: SimConfig  # the running configuration: every applied change is in it
    wall_name: str
    has_world: bool  # a simulated arm (it has an operator's hand to move)

    def snapshot(self) -> dict[str, Any]: ...
    def coupling_state(self) -> tuple[dict[str, float], bool]: ...  # energies, peer mismatch
    def header(self) -> dict[str, Any]: ...


def side_params(config: SimConfig, side: str) -> SideParams:
    """``side``'s parameters in ``config``."""
    return config.master if side == "master" else config.slave


def gain_specs(side: str, params: SideParams, impedance: ImpedanceParams | None) -> list[FieldSpec]:
    """The run-time gains of a side with their current values and the library's bounds."""
    out = []
    for name, (group, path) in GAINS.items():
        if name in MASTER_ONLY and impedance is None:
            continue
        parts = path.split(".")
        holder: Params = impedance if parts[0] == "impedance" and impedance is not None else params
        for p in parts[1:-1] if parts[0] == "impedance" else parts[:-1]:
            holder = getattr(holder, p)
        f = next(f for f in dataclasses.fields(holder) if f.name == parts[-1])
        m = f.metadata
        out.append(
            FieldSpec(
                name,
                group,
                float(getattr(holder, parts[-1])),
                float(cast(float, f.default)),
                m["lo"],
                m["hi"],
                m["lo_open"],
                m["hi_open"],
                m["unit"],
                m["doc"],
            )
        )
    return out


def nested(path: str, value: Any) -> dict[str, Any]:
    """``"a.b.c", v`` -> ``{"a": {"b": {"c": v}}}``."""
    out: dict[str, Any] = {}
    cur = out
    parts = path.split(".")
    for p in parts[:-1]:
        cur = cur.setdefault(p, {})
    cur[parts[-1]] = value
    return out


def merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """Merge nested mapping ``b`` into ``a`` (in place) and return ``a``."""
    for k, v in b.items():
        if isinstance(v, dict) and isinstance(a.get(k), dict):
            merge(a[k], v)
        else:
            a[k] = v
    return a


def link_dict(link: LinkParams) -> dict[str, float]:
    """The network emulation as requests and replies carry it (:meth:`bilateral.config.LinkParams.emulation`)."""
    return link.emulation()


#: ``delay.set`` argument -> the LinkParams field it sets.
LINK_ARGS = {"m2s_s": "m2s_delay_s", "s2m_s": "s2m_delay_s", "jitter_s": "jitter_s", "loss": "loss"}


def coupling_dict(params: CouplingParams, energy: dict[str, float], mismatch: bool) -> dict[str, Any]:
    """A station's coupling as ``coupling show`` and the status give it."""
    return {
        "coupling": params.kind,
        "params": dataclasses.asdict(getattr(params, params.kind)) if params.kind != "direct" else {},
        "energy": energy,
        "peer_mismatch": mismatch,
    }


class RequestHandler:
    """Answers a station's control requests (see :data:`protocol.messages.OPS`)."""

    def __init__(self, view: StationView) -> None:
        self.view = view
        self.table: dict[str, Callable[[Args], Reply | Change]] = {
            "status": self.status,
            "gains.show": self.gains_show,
            "gains.set": self.gains_set,
            "select": self.select,
            "delay.show": self.delay_show,
            "delay.set": self.delay_set,
            "scenario.start": self.scenario_start,
            "scenario.stop": self.scenario_stop,
            "safe": self.safe,  # the safe state: disarmed, scenario stopped, holding home
            "hand": self.hand,
            "coupling.show": self.coupling_show,
            "config.show": self.config_show,
            "coupling.set": self.coupling_set,
            "arm": self.arm,
            "disarm": self.disarm,
        }

    def handle(self, req: Request) -> Reply | Change:
        """The reply to one decoded request, or the change it asks for (validated, complete)."""
        handler = self.table.get(req.op)
        if handler is None:
            return Reply(False, error=f"{req.op}: not handled")
        return handler(req.args)

    # ----- reads -----
    def status(self, a: Args) -> Reply:
        return Reply(True, data=self.view.snapshot())

    def gains_show(self, a: Args) -> Reply:
        v = self.view
        side = side_params(v.config, v.side)
        fields = []
        for f in gain_specs(v.side, side, v.config.impedance if v.side == "master" else None):
            note = AFOB_STABILITY.get(f.name.removeprefix("afob.")) if f.name.startswith("afob.") else None
            if note:  # what the range cannot say: the bound at this station's period
                f = dataclasses.replace(f, doc=f"{f.doc}; stable at {v.period_s * 1e3:g} ms while {note}")
            fields.append(f.to_wire())
        return Reply(
            True, data={"side": v.side, "controller": side.controller, "observer": side.observer, "fields": fields}
        )

    def delay_show(self, a: Args) -> Reply:
        return Reply(True, data=link_dict(self.view.config.link))

    def coupling_show(self, a: Args) -> Reply:
        v = self.view
        params = v.config.coupling
        data = coupling_dict(params, *v.coupling_state())
        # what the range cannot say: the bounds at this station's period
        data["bounds"] = {
            k: f"{why} ({0.5 / v.period_s:g} Hz at {v.period_s * 1e3:g} ms)"
            for k, why in COUPLING_STABILITY.items()
            if k.startswith(f"{params.kind}.")
        }
        return Reply(True, data=data)

    def config_show(self, a: Args) -> Reply:
        """The station's whole configuration as it runs now (recorders start their files with it)."""
        return Reply(True, data={"side": self.view.side, **self.view.header()})

    # ----- changes -----
    def gains_set(self, a: Args) -> Reply | Change:
        v = self.view
        values = a.get("values")
        if not isinstance(values, dict) or not values:
            return Reply(False, error="gains.set needs values: {name: number}")
        side_changes: dict[str, Any] = {}
        imp_changes: dict[str, Any] = {}
        for name, value in values.items():
            if name not in GAINS:
                return Reply(False, error=f"{name}: not a run-time gain (known: {', '.join(GAINS)})")
            if name in MASTER_ONLY and v.side != "master":
                return Reply(False, error=f"{name}: only the master has an impedance filter")
            path = GAINS[name][1]
            if path.startswith("impedance."):
                merge(imp_changes, nested(path.removeprefix("impedance."), value))
            else:
                merge(side_changes, nested(path, value))
        try:
            new_side = with_values(side_params(v.config, v.side), side_changes, v.side)
            new_imp = with_values(v.config.impedance, imp_changes, "impedance") if imp_changes else None
        except ConfigError as err:
            return Reply(False, error=f"{err.key.split('.')[-1].rstrip('_')}: {err.reason}; nothing changed")
        return self._refuse(new_side) or SetSide(new_side, new_imp, "gains", {"applied": values})

    def select(self, a: Args) -> Reply | Change:
        changes = {k: a[k] for k in ("controller", "observer") if k in a}
        if not changes or set(a) - {"controller", "observer"}:
            return Reply(False, error="select takes controller and/or observer")
        try:
            new_side = side_params(self.view.config, self.view.side).replace(**changes)
        except ConfigError as err:
            return Reply(False, error=f"{err}; nothing changed")
        return self._refuse(new_side) or SetSide(
            new_side, None, "laws", {"controller": new_side.controller, "observer": new_side.observer}
        )

    def _refuse(self, side: SideParams) -> Reply | None:
        """The whole change is built and checked here, before the station is touched."""
        problems = side_problems(side, self.view.config.nominal, self.view.period_s)
        if not problems:
            return None
        key, why = problems[0]
        return Reply(False, error=f"{key.split('.')[-1]}: {why}; nothing changed")

    def delay_set(self, a: Args) -> Reply | Change:
        """``{m2s_s, s2m_s, jitter_s, loss}``, any of them (the others stay as they are); seconds."""
        unknown = set(a) - set(LINK_ARGS)
        if unknown:
            return Reply(False, error=f"{sorted(unknown)[0]}: unknown delay setting ({', '.join(LINK_ARGS)})")
        if not a:
            return Reply(False, error=f"delay.set needs at least one of {', '.join(LINK_ARGS)}")
        changes = {}
        for key, field in LINK_ARGS.items():
            if key in a:
                value = a[key]
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    return Reply(False, error=f"{key}: {value!r} is not a number; nothing changed")
                changes[field] = float(value)
        try:
            return SetLink(self.view.config.link.replace(**changes))
        except ConfigError as err:
            key = next(k for k, f in LINK_ARGS.items() if f == err.key)
            meta = LinkParams.schema()[err.key]
            if key == "loss":
                text = f"{a[key]:g} is out of range (allowed 0 to 1)"
            else:
                text = f"{a[key]:g} s is out of range (allowed {meta['lo']:g} to {meta['hi']:g} s)"
            return Reply(False, error=f"{key}: {text}; nothing changed")

    def scenario_start(self, a: Args) -> Reply | Change:
        name, wall = a.get("name"), a.get("wall")
        if not isinstance(name, str) or name not in SCENARIOS:
            return Reply(False, error=f"name: {name!r} is not one of: {', '.join(SCENARIOS)}")
        if wall is not None and (not isinstance(wall, str) or wall not in WALL_PRESETS):
            return Reply(False, error=f"wall: {wall!r} is not one of: {', '.join(WALL_PRESETS)}")
        return StartScenario(name, wall)

    def scenario_stop(self, a: Args) -> Change:
        return StartScenario("manual", self.view.wall_name or None)

    def safe(self, a: Args) -> Change:
        return (Disarm("the safe state was asked for"), self.scenario_stop(a))

    def arm(self, a: Args) -> Reply | Change:
        v = self.view
        if a:
            return Reply(False, error="arm takes no arguments")
        if v.config.arming.mode == "auto":
            return Reply(False, error="arming is auto on this station (--arming auto): it is armed from the start")
        peer = "slave" if v.side == "master" else "master"
        if v.snapshot().get("link_state") != "ok":
            return Reply(False, error=f"no fresh samples from the {peer}: nothing to align to; nothing changed")
        return Arm()

    def disarm(self, a: Args) -> Change:
        why = a.get("why")
        return Disarm(f"disarm requested ({why[:80]})" if isinstance(why, str) and why else "disarm requested")

    def hand(self, a: Args) -> Reply | Change:
        v = self.view
        if v.side != "master":
            return Reply(False, error="hand: only the master has an operator")
        angle = a.get("angle_deg")
        if (
            isinstance(angle, bool)
            or not isinstance(angle, (int, float))
            or not -HAND_RANGE_DEG <= angle <= HAND_RANGE_DEG
        ):
            return Reply(
                False,
                error=f"angle_deg: {angle!r} must be a number in [-{HAND_RANGE_DEG:g}, "
                f"{HAND_RANGE_DEG:g}]; nothing changed",
            )
        if not v.has_world:
            return Reply(False, error="hand: on a real rig the operator's hand is their own; nothing changed")
        return MoveHand(math.radians(angle))

    def coupling_set(self, a: Args) -> Reply | Change:
        """``{"kind": name, "params": {"wave.b_nms_rad": 2.0, ...}}``: the whole new set is checked first."""
        v = self.view
        kind, params = a.get("kind", v.config.coupling.kind), a.get("params", {})
        if not isinstance(kind, str) or kind not in COUPLINGS:
            return Reply(False, error=f"kind: {kind!r} is not one of: {', '.join(COUPLINGS)}; nothing changed")
        if not isinstance(params, dict) or set(a) - {"kind", "params"}:
            return Reply(False, error="coupling.set takes kind and params: {dotted.name: number}")
        changes: dict[str, Any] = {"kind": kind}
        for key, value in params.items():
            if not isinstance(key, str):
                return Reply(False, error=f"{key!r}: not a parameter name; nothing changed")
            merge(changes, nested(key, value))
        try:
            new = with_values(v.config.coupling, changes, "coupling")
        except ConfigError as err:
            return Reply(False, error=f"{err}; nothing changed")
        for key, why in coupling_problems(new, v.period_s):
            return Reply(False, error=f"coupling.{key}: {why}; nothing changed")
        return SetCoupling(new)
