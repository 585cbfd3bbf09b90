"""The wire messages, their msgpack codec and their validation, listed in one module.

Every message carries a type tag and the schema version. Decoding never trusts its input: size,
type, tag, version, field types, finiteness and ranges are checked, and anything wrong raises
:class:`DecodeError` with a short reason the receiver counts under. Nothing here allocates more
than the payload size allows.

| tag | message | key |
|---|---|---|
| ``cs`` | :class:`ControlSample` (both directions) | ``teleop/<rig>/m2s``, ``s2m`` |
| ``tm`` | :class:`Telemetry` (batched, per side) | ``teleop/<rig>/telemetry/<side>`` |
| ``rq`` | :class:`Request` (query payload) | ``teleop/<rig>/ctl/<side>`` |
| ``rp`` | :class:`Reply` (query reply) | ``teleop/<rig>/ctl/<side>`` |
| ``ev`` | :class:`Event` (one thing that happened) | ``teleop/<rig>/events/<side>`` |
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, ClassVar

import msgpack
import numpy as np

from bilateral.sample import FIELDS as SAMPLE_FIELDS
from bilateral.sample import INT_FIELDS as SAMPLE_INT_FIELDS
from bilateral.sample import SEQ_MAX as _SEQ_MAX
from bilateral.sample import WIRE_RANGE as SAMPLE_WIRE_RANGE
from bilateral.sample import Sample
from bilateral.sample import values as sample_values

SCHEMA_VERSION = 4  # 2: the coupling fields in control samples; 3: the sender's epoch; 4: its arming state
MAX_SAMPLE_BYTES = 512
MAX_REQUEST_BYTES = 64 * 1024
MAX_TELEMETRY_BYTES = 4 * 1024 * 1024

#: Requests a station answers. ``args`` per op are documented in the README.
OPS = (
    "status",
    "gains.show",
    "gains.set",
    "delay.show",
    "delay.set",
    "scenario.start",
    "scenario.stop",
    "select",
    "hand",
    "safe",
    "coupling.show",
    "coupling.set",
    "config.show",
    "arm",
    "disarm",
)
#: The operator's intended angle a ``hand`` request may set [deg] (the page's slider spans it).
HAND_RANGE_DEG = 45.0
#: The requests that change nothing: served on ``info/<side>`` as well as ``ctl/<side>``.
READ_ONLY_OPS = ("status", "gains.show", "delay.show", "coupling.show", "config.show")


class DecodeError(ValueError):
    """A message that is dropped; ``reason`` is a short counter name."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


def _finite(name: str, x: Any, lo: float, hi: float) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise DecodeError("bad_type", f"{name} is {type(x).__name__}")
    x = float(x)
    if not math.isfinite(x):
        raise DecodeError("non_finite", name)
    if not lo <= x <= hi:
        raise DecodeError("out_of_range", f"{name}={x:g} outside [{lo:g}, {hi:g}]")
    return float(x)


def _packb(obj: Any) -> bytes:
    out = msgpack.packb(obj)
    assert isinstance(out, bytes)
    return out


def _int(name: str, x: Any, lo: int, hi: int) -> int:
    if isinstance(x, bool) or not isinstance(x, int):
        raise DecodeError("bad_type", f"{name} is {type(x).__name__}")
    if not lo <= x <= hi:
        raise DecodeError("out_of_range", f"{name}={x} outside [{lo}, {hi}]")
    return x


def _unpack(payload: bytes, limit: int) -> Any:
    if len(payload) > limit:
        raise DecodeError("oversized", f"{len(payload)} bytes > {limit}")
    try:
        return msgpack.unpackb(
            payload,
            raw=False,
            strict_map_key=True,
            max_array_len=4096,
            max_map_len=256,
            max_str_len=limit,
            max_bin_len=limit,
        )
    except Exception as err:  # msgpack raises several unrelated types on garbage
        raise DecodeError("undecodable", type(err).__name__) from None


def _check_header(obj: Any, tag: str) -> None:
    if not isinstance(obj, dict):
        raise DecodeError("bad_type", "not a map")
    if obj.get("t") != tag:
        raise DecodeError("wrong_tag", repr(obj.get("t"))[:20])
    if obj.get("v") != SCHEMA_VERSION:
        raise DecodeError("wrong_version", repr(obj.get("v"))[:20])


class ControlSample:
    """The codec of :class:`bilateral.sample.Sample`, one tick's sample from a station to its peer
    (docs/protocol.md): its fields, their order, kinds and accepted ranges come from that one
    definition.

    Encoded as a msgpack array ``["cs", version, <the sample's fields in order>]``: about 130
    bytes, one small datagram. Version 2 added the coupling fields (the energies, the wave, the
    master's reflected torque and the slave's wall model), version 3 the sender's ``epoch``,
    version 4 its arming state; a peer of another version is refused with a message saying so.
    """

    TAG: ClassVar[str] = "cs"
    FIELDS: ClassVar[int] = 2 + len(SAMPLE_FIELDS)

    @staticmethod
    def encode(s: Sample) -> bytes:
        return _packb([ControlSample.TAG, SCHEMA_VERSION, *sample_values(s)])

    @classmethod
    def decode(cls, payload: bytes) -> Sample:
        """The sample, or :class:`DecodeError` naming what is wrong (never anything else)."""
        if len(payload) > MAX_SAMPLE_BYTES:
            raise DecodeError("oversized", f"{len(payload)} bytes > {MAX_SAMPLE_BYTES}")
        try:  # (msgpack bounds every length by the payload's size, here at most 512 bytes)
            obj = msgpack.unpackb(payload)
        except Exception as err:  # msgpack raises several unrelated types on garbage
            raise DecodeError("undecodable", type(err).__name__) from None
        s = _fast_sample(obj)
        if s is not None:
            return s
        if not isinstance(obj, list):
            raise DecodeError("bad_type", "not an array")
        if len(obj) >= 2 and obj[0] == cls.TAG and obj[1] != SCHEMA_VERSION:
            raise DecodeError(
                "wrong_version",
                f"the peer speaks schema version {obj[1]!r}, this station "
                f"{SCHEMA_VERSION}: run the same release on both stations",
            )
        if len(obj) != cls.FIELDS:
            raise DecodeError("bad_length", f"{len(obj)} fields")
        if obj[0] != cls.TAG:
            raise DecodeError("wrong_tag", repr(obj[0])[:20])
        vals = obj[2:]
        # something is wrong (or an integer where a float belongs, which is accepted): the slow path
        # says which field and why
        out: list[Any] = []
        for (name, is_int, lo, hi), x in zip(_SAMPLE_CHECKS, vals, strict=True):
            out.append(_int(name, x, int(lo), int(hi)) if is_int else _finite(name, x, lo, hi))
        return Sample(*out)


#: (name, integer?, lo, hi) per sample field, in wire order.
_SAMPLE_CHECKS = tuple((k, k in SAMPLE_INT_FIELDS, *SAMPLE_WIRE_RANGE[k]) for k in SAMPLE_FIELDS)


def _fast_path() -> Any:
    """The decoder's fast path, written out from :data:`_SAMPLE_CHECKS` as one expression: the
    header (an array of the right length, tag, version), then each field of the Python type msgpack
    gives it (``type(x) is float``: never a bool, nor an int) and within its wire range (NaN fails
    every comparison). It returns the sample, or None and the slow path says what is wrong. Generated
    once at import, as :mod:`dataclasses` writes an ``__init__``: a loop over the 18 fields cost
    2.1 us of the 4.3 us a decode took, the whole decode now ~2.8 us (``teleop bench link``)."""
    names = [f"f{i}" for i in range(len(_SAMPLE_CHECKS))]
    terms = [
        f"t({n}) is {'i' if is_int else 'f'} and {float(lo)!r} <= {n} <= {float(hi)!r}"
        for n, (_, is_int, lo, hi) in zip(names, _SAMPLE_CHECKS, strict=True)
    ]
    fields = ", ".join(names)
    src = (
        "def fast(obj, t=type, i=int, f=float, lst=list, n=len):\n"
        f"    if t(obj) is not lst or n(obj) != {ControlSample.FIELDS}:\n"
        "        return None\n"
        f"    tag, version, {fields} = obj\n"
        f"    if tag == {ControlSample.TAG!r} and version == {SCHEMA_VERSION!r} and " + " and ".join(terms) + ":\n"
        f"        return Sample({fields})\n"
        "    return None\n"
    )
    scope: dict[str, Any] = {"Sample": Sample}
    exec(compile(src, "<protocol.messages: the sample decoder's fast path>", "exec"), scope)  # noqa: S102 (our text)
    return scope["fast"]


#: A well-formed sample's wire values -> the sample; None for anything else (the slow path says why).
_fast_sample: Callable[[Any], Sample | None] = _fast_path()


@dataclasses.dataclass(frozen=True)
class Telemetry:
    """A batch of per-tick channels from one station, plus its status snapshot.

    Channels are float32 arrays of equal length ``n`` (one entry per control tick, oldest first),
    sent as little-endian bytes.
    """

    TAG: ClassVar[str] = "tm"
    side: str
    seq: int
    channels: dict[str, np.ndarray]
    status: dict[str, Any]

    def encode(self) -> bytes:
        chans = {k: np.asarray(v, dtype="<f4").tobytes() for k, v in self.channels.items()}
        return _packb(
            {"t": self.TAG, "v": SCHEMA_VERSION, "side": self.side, "seq": self.seq, "ch": chans, "st": self.status}
        )

    @classmethod
    def decode(cls, payload: bytes) -> Telemetry:
        obj = _unpack(payload, MAX_TELEMETRY_BYTES)
        _check_header(obj, cls.TAG)
        side = obj.get("side")
        if side not in ("master", "slave"):
            raise DecodeError("bad_field", "side")
        chans_raw = obj.get("ch")
        if not isinstance(chans_raw, dict) or not isinstance(obj.get("st"), dict):
            raise DecodeError("bad_field", "ch/st")
        chans: dict[str, np.ndarray] = {}
        n = None
        for k, v in chans_raw.items():
            if not isinstance(v, bytes) or len(v) % 4:
                raise DecodeError("bad_field", f"channel {k!r}")
            arr = np.frombuffer(v, dtype="<f4")
            if n is not None and arr.size != n:
                raise DecodeError("bad_length", f"channel {k!r}")
            n = arr.size
            chans[k] = arr
        return cls(side=side, seq=_int("seq", obj.get("seq"), 0, _SEQ_MAX), channels=chans, status=obj["st"])


def _check_args(x: Any, depth: int = 0) -> None:
    if depth > 4:
        raise DecodeError("bad_field", "args nested too deeply")
    if isinstance(x, dict):
        for k, v in x.items():
            if not isinstance(k, str):
                raise DecodeError("bad_field", "non-string key")
            _check_args(v, depth + 1)
    elif isinstance(x, list):
        for v in x:
            _check_args(v, depth + 1)
    elif isinstance(x, float):
        if not math.isfinite(x):
            raise DecodeError("non_finite", "argument")
    elif not (x is None or isinstance(x, (bool, int, str))):
        raise DecodeError("bad_type", type(x).__name__)


@dataclasses.dataclass(frozen=True)
class Request:
    """A control request (the payload of a Zenoh query to ``teleop/<rig>/ctl/<side>``)."""

    TAG: ClassVar[str] = "rq"
    op: str
    args: dict[str, Any] = dataclasses.field(default_factory=dict)

    def encode(self) -> bytes:
        return _packb({"t": self.TAG, "v": SCHEMA_VERSION, "op": self.op, "args": self.args})

    @classmethod
    def decode(cls, payload: bytes) -> Request:
        obj = _unpack(payload, MAX_REQUEST_BYTES)
        _check_header(obj, cls.TAG)
        op, args = obj.get("op"), obj.get("args", {})
        if op not in OPS:
            raise DecodeError("unknown_op", repr(op)[:40])
        if not isinstance(args, dict):
            raise DecodeError("bad_field", "args")
        _check_args(args)
        return cls(op=op, args=args)


@dataclasses.dataclass(frozen=True)
class Reply:
    """A station's answer: ``ok`` with ``data``, or not ok with ``error`` naming the reason."""

    TAG: ClassVar[str] = "rp"
    ok: bool
    data: dict[str, Any] = dataclasses.field(default_factory=dict)
    error: str = ""

    def encode(self) -> bytes:
        return _packb(
            {"t": self.TAG, "v": SCHEMA_VERSION, "ok": self.ok, "data": _plain(self.data), "error": self.error}
        )

    @classmethod
    def decode(cls, payload: bytes) -> Reply:
        obj = _unpack(payload, MAX_TELEMETRY_BYTES)
        _check_header(obj, cls.TAG)
        if not isinstance(obj.get("ok"), bool) or not isinstance(obj.get("data"), dict):
            raise DecodeError("bad_field", "ok/data")
        return cls(ok=obj["ok"], data=obj["data"], error=str(obj.get("error", "")))


#: What a station's events say happened: a scenario started, the link changed state, the door
#: said something (a clock re-learnt, a restarted peer), the loop stalled, samples were dropped,
#: gains / laws / delay / coupling were changed, a control request was handled (its op, args,
#: sender, outcome).
EVENT_KINDS = (
    "scenario",
    "link",
    "arming",
    "door",
    "watchdog",
    "drops",
    "gains",
    "laws",
    "delay",
    "coupling",
    "request",
)
MAX_EVENT_BYTES = 64 * 1024


@dataclasses.dataclass(frozen=True)
class Event:
    """One thing that happened at a station, published on ``teleop/<rig>/events/<side>`` (and
    recorded): ``kind`` one of :data:`EVENT_KINDS`, ``t_s`` the station's clock, ``detail`` what
    the kind says."""

    TAG: ClassVar[str] = "ev"
    side: str
    kind: str
    t_s: float
    detail: dict[str, Any] = dataclasses.field(default_factory=dict)

    def encode(self) -> bytes:
        return _packb(
            {
                "t": self.TAG,
                "v": SCHEMA_VERSION,
                "side": self.side,
                "kind": self.kind,
                "t_s": self.t_s,
                "detail": _plain(self.detail),
            }
        )

    @classmethod
    def decode(cls, payload: bytes) -> Event:
        obj = _unpack(payload, MAX_EVENT_BYTES)
        _check_header(obj, cls.TAG)
        side, kind, detail = obj.get("side"), obj.get("kind"), obj.get("detail", {})
        if side not in ("master", "slave"):
            raise DecodeError("bad_field", "side")
        if kind not in EVENT_KINDS:
            raise DecodeError("bad_field", f"kind {str(kind)[:20]!r}")
        if not isinstance(detail, dict):
            raise DecodeError("bad_field", "detail")
        return cls(side, kind, _finite("t_s", obj.get("t_s"), -1e12, 1e12), detail)

    def as_dict(self) -> dict[str, Any]:
        """The recorded form (``/events``: side, kind, t_s, detail)."""
        return {"side": self.side, "kind": self.kind, "t_s": self.t_s, "detail": self.detail}


def _plain(x: Any) -> Any:
    """numpy scalars and tuples to msgpack-friendly Python values; NaN/inf to None."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


#: Every message type, by tag (for tools that dispatch on the tag).
MESSAGES = {m.TAG: m for m in (ControlSample, Telemetry, Request, Reply, Event)}
