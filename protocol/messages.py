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
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import msgpack
import numpy as np

SCHEMA_VERSION = 2  # 2: the coupling fields in control samples
MAX_SAMPLE_BYTES = 512
MAX_REQUEST_BYTES = 64 * 1024
MAX_TELEMETRY_BYTES = 4 * 1024 * 1024
_SEQ_MAX = 2**62

#: Requests a station answers. ``args`` per op are documented in the README.
OPS = (
    "status", "gains.show", "gains.set", "delay.show", "delay.set", "scenario.start", "scenario.stop",
    "select", "hand", "safe", "coupling.show", "coupling.set", "config.show",
)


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
        return msgpack.unpackb(payload, raw=False, strict_map_key=True,
                               max_array_len=4096, max_map_len=256, max_str_len=limit, max_bin_len=limit)
    except Exception as err:  # msgpack raises several unrelated types on garbage
        raise DecodeError("undecodable", type(err).__name__) from None


def _check_header(obj: Any, tag: str) -> None:
    if not isinstance(obj, dict):
        raise DecodeError("bad_type", "not a map")
    if obj.get("t") != tag:
        raise DecodeError("wrong_tag", repr(obj.get("t"))[:20])
    if obj.get("v") != SCHEMA_VERSION:
        raise DecodeError("wrong_version", repr(obj.get("v"))[:20])


@dataclasses.dataclass(frozen=True)
class ControlSample:
    """One tick's sample from a station to its peer (docs/protocol.md).

    Encoded as a msgpack array ``["cs", version, seq, t_s, theta, omega, tau_hat, echo_seq,
    echo_hold, coupling, e_in, e_out, wave, tau_r, model_theta, model_k]``: about 120 bytes, so it
    fits one small datagram. Version 2 added the coupling fields (the energies, the wave, the
    master's reflected torque and the slave's wall model); a version-1 peer is refused.
    """

    TAG: ClassVar[str] = "cs"
    seq: int  # sender's sequence number
    t_s: float  # sender's monotonic clock [s], never compared across hosts
    theta_rad: float  # encoder angle
    omega_rad_s: float  # filtered velocity
    tau_hat_nm: float  # selected external-torque estimate
    echo_seq: int  # last sequence received from the peer (-1: none)
    echo_hold_s: float  # how long that sample was held before this one was sent
    coupling: int = 0  # the sender's coupling (bilateral.coupling.CODE)
    e_in_j: float = 0.0  # cumulative energy into the channel at the sender's port [J]
    e_out_j: float = 0.0  # cumulative energy out of the channel at the sender's port [J]
    wave: float = 0.0  # outgoing wave variable (wave coupling)
    tau_r_nm: float = 0.0  # master: the torque the channel applies to it
    model_theta_rad: float = 0.0  # slave (mmt): wall angle of its model
    model_k_nm_rad: float = 0.0  # slave (mmt): wall stiffness, signed by the wall's side; 0 = none

    FIELDS: ClassVar[int] = 16

    def encode(self) -> bytes:
        return _packb([self.TAG, SCHEMA_VERSION, self.seq, self.t_s, self.theta_rad, self.omega_rad_s,
                       self.tau_hat_nm, self.echo_seq, self.echo_hold_s, self.coupling, self.e_in_j,
                       self.e_out_j, self.wave, self.tau_r_nm, self.model_theta_rad, self.model_k_nm_rad])

    @classmethod
    def decode(cls, payload: bytes) -> ControlSample:
        obj = _unpack(payload, MAX_SAMPLE_BYTES)
        if not isinstance(obj, list):
            raise DecodeError("bad_type", "not an array")
        if len(obj) >= 2 and obj[0] == cls.TAG and obj[1] != SCHEMA_VERSION:
            raise DecodeError("wrong_version", f"the peer speaks schema version {obj[1]!r}, this station "
                                               f"{SCHEMA_VERSION}: run the same release on both stations")
        if len(obj) != cls.FIELDS:
            raise DecodeError("bad_length", f"{len(obj)} fields")
        if obj[0] != cls.TAG:
            raise DecodeError("wrong_tag", repr(obj[0])[:20])
        big = 1e6  # energies: joules accumulated over a long session
        return cls(
            seq=_int("seq", obj[2], 0, _SEQ_MAX),
            t_s=_finite("t_s", obj[3], -1e12, 1e12),
            theta_rad=_finite("theta_rad", obj[4], -2 * math.pi, 2 * math.pi),
            omega_rad_s=_finite("omega_rad_s", obj[5], -1e3, 1e3),
            tau_hat_nm=_finite("tau_hat_nm", obj[6], -1e3, 1e3),
            echo_seq=_int("echo_seq", obj[7], -1, _SEQ_MAX),
            echo_hold_s=_finite("echo_hold_s", obj[8], 0.0, 3600.0),
            coupling=_int("coupling", obj[9], 0, 15),
            e_in_j=_finite("e_in_j", obj[10], 0.0, big),
            e_out_j=_finite("e_out_j", obj[11], 0.0, big),
            wave=_finite("wave", obj[12], -1e4, 1e4),
            tau_r_nm=_finite("tau_r_nm", obj[13], -1e3, 1e3),
            model_theta_rad=_finite("model_theta_rad", obj[14], -2 * math.pi, 2 * math.pi),
            model_k_nm_rad=_finite("model_k_nm_rad", obj[15], -1e5, 1e5),
        )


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
        return _packb({"t": self.TAG, "v": SCHEMA_VERSION, "side": self.side, "seq": self.seq,
                              "ch": chans, "st": self.status})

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
        return _packb({"t": self.TAG, "v": SCHEMA_VERSION, "ok": self.ok, "data": _plain(self.data),
                              "error": self.error})

    @classmethod
    def decode(cls, payload: bytes) -> Reply:
        obj = _unpack(payload, MAX_TELEMETRY_BYTES)
        _check_header(obj, cls.TAG)
        if not isinstance(obj.get("ok"), bool) or not isinstance(obj.get("data"), dict):
            raise DecodeError("bad_field", "ok/data")
        return cls(ok=obj["ok"], data=obj["data"], error=str(obj.get("error", "")))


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
MESSAGES = {m.TAG: m for m in (ControlSample, Telemetry, Request, Reply)}
