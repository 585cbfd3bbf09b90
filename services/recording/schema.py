"""The recordings' messages: the JSON Schema of each channel and the topic it is on, the clean
JSON form of a message, the header, a batch of ticks as messages."""

from __future__ import annotations

import json
import math
import socket
import time
from collections.abc import Iterator
from typing import Any

from bilateral.record import FIELDS, OPTIONAL_FIELDS
from bilateral.sample import FIELDS as SAMPLE_FIELDS
from bilateral.sample import INT_FIELDS as SAMPLE_INT_FIELDS

_NUM = {"type": ["number", "null"]}
_SAMPLE_PROPS = {k: ({"type": "integer"} if k in SAMPLE_INT_FIELDS else _NUM) for k in SAMPLE_FIELDS}

SCHEMAS: dict[str, dict[str, Any]] = {
    "teleop.Config": {
        "type": "object",
        "required": ["software_version", "host", "sides", "config", "dt_s"],
        "properties": {
            "software_version": {"type": "string"},
            "host": {"type": "string"},
            "sides": {"type": "array", "items": {"enum": ["master", "slave"]}},
            "mode": {"enum": ["simulation", "station", "recorder"]},
            "rig": {"type": "string"},
            "dt_s": {"type": "number"},
            "config": {"type": "object"},
            "created_unix_s": {"type": "number"},
        },
    },
    "teleop.State": {
        "type": "object",
        "required": ["tick", *(k for k in FIELDS if k not in OPTIONAL_FIELDS)],
        "properties": {"tick": {"type": "integer"}, **{k: _NUM for k in FIELDS}},
    },
    "teleop.Input": {
        "type": "object",
        "required": ["tick", "now_s", "dt_s", "theta_rad", "p1_bar", "p2_bar"],
        "properties": {
            "tick": {"type": "integer"},
            "now_s": _NUM,
            "dt_s": _NUM,
            "theta_rad": _NUM,
            "p1_bar": _NUM,
            "p2_bar": _NUM,
        },
    },
    "teleop.Received": {
        "type": "object",
        "required": ["tick", "sample", "arrived_s", "released_s", "budget_s"],
        "properties": {
            "tick": {"type": "integer"},
            "arrived_s": _NUM,
            "released_s": _NUM,
            "budget_s": _NUM,
            "sample": {"type": "object", "required": list(SAMPLE_FIELDS), "properties": _SAMPLE_PROPS},
        },
    },
    "teleop.Sample": {
        "type": "object",
        "required": ["tick", *SAMPLE_FIELDS],
        "properties": {"tick": {"type": "integer"}, **_SAMPLE_PROPS},
    },
    "teleop.StationOp": {
        "type": "object",
        "required": ["tick", "op", "args"],
        "properties": {"tick": {"type": "integer"}, "op": {"type": "string"}, "args": {"type": "object"}},
    },
    "teleop.Event": {
        "type": "object",
        "required": ["side", "kind", "t_s"],
        "properties": {
            "side": {"type": "string"},
            "kind": {"type": "string"},
            "t_s": _NUM,
            "detail": {"type": "object"},
        },
    },
    "teleop.Request": {
        "type": "object",
        "required": ["side", "op", "ok"],
        "properties": {
            "side": {"type": "string"},
            "op": {"type": "string"},
            "args": {"type": "object"},
            "from": {"type": "string"},
            "ok": {"type": "boolean"},
            "error": {"type": "string"},
            "data": {},
            "t_s": _NUM,
        },
    },
    "teleop.RecorderStats": {
        "type": "object",
        "required": ["dropped", "queue_high_water", "bytes"],
        "properties": {
            "dropped": {"type": "integer"},
            "queue_high_water": {"type": "integer"},
            "bytes": {"type": "integer"},
            "final": {"type": "boolean"},
        },
    },
}

TOPICS: dict[str, str] = {
    "/config": "teleop.Config",
    "/events": "teleop.Event",
    "/requests": "teleop.Request",
    "/recorder": "teleop.RecorderStats",
    **{
        f"/{side}/{what}": schema
        for side in ("master", "slave")
        for what, schema in (
            ("state", "teleop.State"),
            ("input", "teleop.Input"),
            ("received", "teleop.Received"),
            ("sent", "teleop.Sample"),
            ("op", "teleop.StationOp"),
        )
    },
}


def clean(x: Any) -> Any:
    """JSON-able: NaN and infinities as null (the files stay strict JSON), tuples as lists."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [clean(v) for v in x]
    return x


_dumps = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode


def encode(msg: dict[str, Any]) -> bytes:
    return _dumps(clean(msg)).encode()


def header(sides: list[str], config: dict[str, Any], dt_s: float, mode: str, rig: str = "") -> dict[str, Any]:
    """The ``/config`` message every recording starts with."""
    from services import version

    return {
        "software_version": version(),
        "host": socket.gethostname(),
        "sides": sides,
        "mode": mode,
        "rig": rig,
        "dt_s": dt_s,
        "config": config,
        "created_unix_s": time.time(),
    }


def tick_messages(
    side: str, rows: dict[str, list[float]], inputs: list[Any], sent: list[Any], received: list[Any], ops: list[Any]
) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log time ns, message) for a batch of ticks of one station: the record rows (one per
    tick, aligned with ``inputs``) and the :class:`bilateral.record.TickLog` batch. The per-tick
    messages come out JSON-clean already (NaN as None), so the writer encodes them without :func:`clean`'s walk
    (``_Writer.write(..., is_clean=True)``)."""
    names = list(rows)
    cols = [[v if v == v and v not in _INF else None for v in rows[name]] for name in names]
    ops_at: dict[int, list[Any]] = {}
    for o in ops:
        ops_at.setdefault(o[0], []).append(o)
    rx_at: dict[int, list[Any]] = {}
    for r in received:
        rx_at.setdefault(r[0], []).append(r)
    for i, (tick, now, dt, theta, p1, p2) in enumerate(inputs):
        ns = int(now * 1e9)
        for k, op, args in ops_at.get(tick, ()):
            yield f"/{side}/op", ns, clean({"tick": k, "op": op, "args": args})
        for k, values, arrived, released, budget in rx_at.get(tick, ()):
            yield (
                f"/{side}/received",
                ns,
                clean(
                    {
                        "tick": k,
                        "sample": dict(zip(SAMPLE_FIELDS, values, strict=True)),
                        "arrived_s": arrived,
                        "released_s": released,
                        "budget_s": budget,
                    }
                ),
            )
        yield (
            f"/{side}/input",
            ns,
            {"tick": tick, "now_s": now, "dt_s": dt, "theta_rad": _ok(theta), "p1_bar": _ok(p1), "p2_bar": _ok(p2)},
        )
        state = dict(zip(names, [c[i] for c in cols], strict=True))
        state["tick"] = tick
        yield f"/{side}/state", ns, state
        s = sent[i][1]
        yield f"/{side}/sent", ns, {"tick": tick, **{k: _ok(getattr(s, k)) for k in SAMPLE_FIELDS}}


_INF = (math.inf, -math.inf)


def _ok(v: Any) -> Any:
    return v if not isinstance(v, float) or math.isfinite(v) else None
