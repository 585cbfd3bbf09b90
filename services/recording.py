"""Recordings: MCAP files of JSON messages on JSON-Schema channels (Foxglove and PlotJuggler open them).

Channels (topic -> schema; ``<side>`` is ``master`` or ``slave``):

| topic | schema | one message per |
|---|---|---|
| ``/config`` | ``teleop.Config`` | recording: the full configuration, software version, host, side(s), rate |
| ``/<side>/state`` | ``teleop.State`` | tick: the per-tick record (``bilateral/record.py``), plus ``tick`` |
| ``/<side>/input`` | ``teleop.Input`` | tick: the station's clock and measurement (what replay feeds back) |
| ``/<side>/received`` | ``teleop.Received`` | new newest sample: every field, with arrival, release and budget stamps |
| ``/<side>/sent`` | ``teleop.Sample`` | tick: the control sample sent (the sender's stamp is its ``t_s``) |
| ``/<side>/op`` | ``teleop.StationOp`` | operation done to the station between ticks (``bilateral/journal.py``) |
| ``/events`` | ``teleop.Event`` | event: scenario, link lost/restored, watchdog, gains/coupling/delay change, drops |
| ``/requests`` | ``teleop.Request`` | control request handled: op, args, who sent it, the reply |
| ``/recorder`` | ``teleop.RecorderStats`` | second, and at the end: messages dropped, queue high-water mark, bytes |

Floats are written with Python's shortest round-trip repr, so every number reads back bit for bit;
NaN ("not applicable") is written as null. A writer never blocks its producer: a bounded queue to a
writer thread, drops counted (and written into the file), chunks flushed at least every second (a
SIGKILL loses at most that, and the file still reads: :func:`read`), a full disk or an unwritable path
is one warning line and the producer carries on.
"""

from __future__ import annotations

import json
import logging
import math
import queue
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from bilateral.record import FIELDS, SAMPLE_FIELDS

log = logging.getLogger("teleop.recording")

_NUM = {"type": ["number", "null"]}
_SAMPLE_PROPS = {k: ({"type": "integer"} if k in ("seq", "echo_seq", "coupling") else _NUM) for k in SAMPLE_FIELDS}

SCHEMAS: dict[str, dict[str, Any]] = {
    "teleop.Config": {
        "type": "object", "required": ["software_version", "host", "sides", "config", "dt_s"],
        "properties": {"software_version": {"type": "string"}, "host": {"type": "string"},
                       "sides": {"type": "array", "items": {"enum": ["master", "slave"]}},
                       "mode": {"enum": ["simulation", "station", "recorder"]},
                       "rig": {"type": "string"}, "dt_s": {"type": "number"}, "config": {"type": "object"},
                       "created_unix_s": {"type": "number"}}},
    "teleop.State": {"type": "object", "required": ["tick", *FIELDS],
                     "properties": {"tick": {"type": "integer"}, **{k: _NUM for k in FIELDS}}},
    "teleop.Input": {"type": "object", "required": ["tick", "now_s", "dt_s", "theta_rad", "p1_bar", "p2_bar"],
                     "properties": {"tick": {"type": "integer"}, "now_s": _NUM, "dt_s": _NUM, "theta_rad": _NUM,
                                    "p1_bar": _NUM, "p2_bar": _NUM}},
    "teleop.Received": {"type": "object", "required": ["tick", "sample", "arrived_s", "released_s", "budget_s"],
                        "properties": {"tick": {"type": "integer"}, "arrived_s": _NUM, "released_s": _NUM,
                                       "budget_s": _NUM,
                                       "sample": {"type": "object", "required": list(SAMPLE_FIELDS),
                                                  "properties": _SAMPLE_PROPS}}},
    "teleop.Sample": {"type": "object", "required": ["tick", *SAMPLE_FIELDS],
                      "properties": {"tick": {"type": "integer"}, **_SAMPLE_PROPS}},
    "teleop.StationOp": {"type": "object", "required": ["tick", "op", "args"],
                         "properties": {"tick": {"type": "integer"}, "op": {"type": "string"},
                                        "args": {"type": "object"}}},
    "teleop.Event": {"type": "object", "required": ["side", "kind", "t_s"],
                     "properties": {"side": {"type": "string"}, "kind": {"type": "string"}, "t_s": _NUM,
                                    "detail": {"type": "object"}}},
    "teleop.Request": {"type": "object", "required": ["side", "op", "ok"],
                       "properties": {"side": {"type": "string"}, "op": {"type": "string"}, "args": {"type": "object"},
                                      "from": {"type": "string"}, "ok": {"type": "boolean"},
                                      "error": {"type": "string"}, "data": {}, "t_s": _NUM}},
    "teleop.RecorderStats": {"type": "object", "required": ["dropped", "queue_high_water", "bytes"],
                             "properties": {"dropped": {"type": "integer"}, "queue_high_water": {"type": "integer"},
                                            "bytes": {"type": "integer"}, "final": {"type": "boolean"}}},
}

TOPICS: dict[str, str] = {
    "/config": "teleop.Config", "/events": "teleop.Event", "/requests": "teleop.Request",
    "/recorder": "teleop.RecorderStats",
    **{f"/{side}/{what}": schema for side in ("master", "slave")
       for what, schema in (("state", "teleop.State"), ("input", "teleop.Input"), ("received", "teleop.Received"),
                            ("sent", "teleop.Sample"), ("op", "teleop.StationOp"))},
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


def encode(msg: dict[str, Any]) -> bytes:
    return json.dumps(clean(msg), allow_nan=False, separators=(",", ":")).encode()


def header(sides: list[str], config: dict[str, Any], dt_s: float, mode: str, rig: str = "") -> dict[str, Any]:
    """The ``/config`` message every recording starts with."""
    from services.cli import version

    return {"software_version": version(), "host": socket.gethostname(), "sides": sides, "mode": mode, "rig": rig,
            "dt_s": dt_s, "config": config, "created_unix_s": time.time()}


def tick_messages(side: str, rows: dict[str, list[float]], inputs: list[Any], sent: list[Any], received: list[Any],
                  ops: list[Any]) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log time ns, message) for a batch of ticks of one station: the record rows (one per
    tick, aligned with ``inputs``) and the :class:`bilateral.record.TickLog` batch."""
    names = list(rows)
    for i, (tick, now, dt, theta, p1, p2) in enumerate(inputs):
        ns = int(now * 1e9)
        for k, op, args in (o for o in ops if o[0] == tick):
            yield f"/{side}/op", ns, {"tick": k, "op": op, "args": args}
        for k, values, arrived, released, budget in (r for r in received if r[0] == tick):
            yield f"/{side}/received", ns, {"tick": k, "sample": dict(zip(SAMPLE_FIELDS, values, strict=True)),
                                            "arrived_s": arrived, "released_s": released, "budget_s": budget}
        yield f"/{side}/input", ns, {"tick": tick, "now_s": now, "dt_s": dt, "theta_rad": theta, "p1_bar": p1,
                                     "p2_bar": p2}
        state = {"tick": tick}
        for name in names:
            state[name] = rows[name][i]
        yield f"/{side}/state", ns, state
        s = sent[i][1]
        yield f"/{side}/sent", ns, {"tick": tick, **{k: getattr(s, k) for k in SAMPLE_FIELDS}}


class McapFile:
    """One MCAP file being written (JSON channels registered as used); not thread-safe."""

    def __init__(self, path: Path) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = path
        self._f = open(path, "wb")  # noqa: SIM115 (closed in close())
        self._w = Writer(self._f, chunk_size=512 * 1024, compression=CompressionType.ZSTD)
        self._w.start(profile="", library="teleop")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq = 0

    def write(self, topic: str, log_ns: int, msg: dict[str, Any]) -> None:
        ch = self._channels.get(topic)
        if ch is None:
            schema_name = TOPICS.get(topic, "teleop.Event")
            sid = self._schemas.get(schema_name)
            if sid is None:
                sid = self._w.register_schema(schema_name, "jsonschema", json.dumps(SCHEMAS[schema_name]).encode())
                self._schemas[schema_name] = sid
            ch = self._channels[topic] = self._w.register_channel(topic, "json", sid)
        self._seq += 1
        self._w.add_message(ch, log_time=log_ns, data=encode(msg), publish_time=log_ns, sequence=self._seq)

    def flush(self) -> None:
        self._w.flush()

    def tell(self) -> int:
        return self._f.tell()

    def close(self) -> None:
        try:
            self._w.finish()
        finally:
            self._f.close()


class Recorder:
    """A writer thread behind a bounded queue. :meth:`put` never blocks and never raises.

    Args:
        path: The file (with ``split_mb``: its stem gets ``_000``, ``_001``, ... as it rotates).
        first: The ``/config`` message.
        max_items: Queue bound (items are batches or single messages).
        split_mb: Start a new file past this size (each new file starts with ``/config`` again).
        flush_s: The longest a written message waits in the writer before it reaches the file.
    """

    def __init__(self, path: str | Path, first: dict[str, Any], max_items: int = 4096, split_mb: float = 0.0,
                 flush_s: float = 0.5) -> None:
        self.base = Path(path)
        self.first = first
        self.split_bytes = int(split_mb * 1e6)
        self.flush_s = flush_s
        self._q: queue.Queue[Any] = queue.Queue(maxsize=max_items)
        self.dropped = 0  # messages (a dropped batch counts its ticks' messages)
        self.high_water = 0
        self.bytes = 0
        self.files: list[Path] = []
        self.error = ""
        self._file: McapFile | None = None
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._open()
        self._thread.start()

    # ----- producer side -----
    def put(self, topic: str, log_ns: int, msg: dict[str, Any]) -> None:
        self._offer(("msg", topic, log_ns, msg), 1)

    def put_ticks(self, side: str, rows: dict[str, list[float]], batch: tuple[Any, ...]) -> None:
        """A batch of ticks (record rows and the TickLog batch), expanded in the writer thread."""
        self._offer(("ticks", side, rows, batch), 5 * len(batch[0]))

    def _offer(self, item: Any, weight: int) -> None:
        if self.error:
            self.dropped += weight
            return
        try:
            self._q.put_nowait(item)
            self.high_water = max(self.high_water, self._q.qsize())
        except queue.Full:
            self.dropped += weight

    def status(self) -> dict[str, Any]:
        return {"file": str(self.files[-1]) if self.files else "", "dropped": self.dropped,
                "queue_high_water": self.high_water, "bytes": self.bytes, "error": self.error}

    def close(self, timeout_s: float = 10.0) -> None:
        """Write what is queued, the final counts, and close the file."""
        try:
            self._q.put(None, timeout=timeout_s)
        except queue.Full:
            self.dropped += 1
        self._thread.join(timeout_s)

    # ----- writer side -----
    def _path(self) -> Path:
        if not self.split_bytes:
            return self.base
        return self.base.with_name(f"{self.base.stem}_{len(self.files):03d}{self.base.suffix or '.mcap'}")

    def _open(self) -> None:
        try:
            path = self._path()
            if path.parent and not path.parent.exists():
                path.parent.mkdir(parents=True, exist_ok=True)
            self._file = McapFile(path)
            self.files.append(path)
            self._file.write("/config", int(time.monotonic() * 1e9), self.first)
        except (OSError, ImportError) as err:
            self._fail(err)

    def _fail(self, err: BaseException) -> None:
        if not self.error:
            self.error = f"recording to {self.base} stopped: {err}"
            log.warning("%s; the station keeps running", self.error)
        self._file = None

    def _stats(self, final: bool = False) -> dict[str, Any]:
        return {"dropped": self.dropped, "queue_high_water": self.high_water, "bytes": self.bytes, "final": final}

    def _run(self) -> None:
        last_flush = time.monotonic()
        while True:
            try:
                item = self._q.get(timeout=self.flush_s)
            except queue.Empty:
                item = "flush"
            f = self._file
            try:
                if item is None:
                    if f is not None:
                        f.write("/recorder", int(time.monotonic() * 1e9), self._stats(final=True))
                        f.close()
                        self.bytes = f.path.stat().st_size if f.path.exists() else self.bytes
                    return
                if f is not None and item != "flush":
                    if item[0] == "msg":
                        f.write(item[1], item[2], item[3])
                    else:
                        _, side, rows, batch = item
                        for topic, ns, msg in tick_messages(side, rows, *batch):
                            f.write(topic, ns, msg)
                now = time.monotonic()
                if f is not None and now - last_flush >= self.flush_s:
                    last_flush = now
                    f.write("/recorder", int(now * 1e9), self._stats())
                    f.flush()
                    self.bytes = f.tell()
                    if self.split_bytes and self.bytes > self.split_bytes:
                        f.close()
                        self._open()
            except (OSError, ValueError) as err:  # a full disk, a closed file: say so once, go on
                self._fail(err)


def write_simulation(path: str | Path, config: dict[str, Any], dt_s: float, records: dict[str, dict[str, list[float]]],
                     logs: dict[str, Any], events: list[dict[str, Any]] | None = None) -> Path:
    """A finished simulation as one recording (both stations; no queue: nothing is real time)."""
    path = Path(path)
    f = McapFile(path)
    try:
        f.write("/config", 0, header(["master", "slave"], config, dt_s, "simulation"))
        for ev in events or []:
            f.write("/events", int(ev["t_s"] * 1e9), ev)
        for side in ("master", "slave"):
            for topic, ns, msg in tick_messages(side, records[side], *logs[side].take()):
                f.write(topic, ns, msg)
        f.write("/recorder", 0, {"dropped": 0, "queue_high_water": 0, "bytes": f.tell(), "final": True})
    finally:
        f.close()
    return path


def read(path: str | Path, topics: set[str] | None = None) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log time ns, message) in file order; a truncated file (a killed writer) yields what
    it holds and stops."""
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader

    with open(path, "rb") as fh:
        reader = NonSeekingReader(fh, validate_crcs=True)
        try:
            for _, channel, message in reader.iter_messages(topics=list(topics) if topics else None,
                                                            log_time_order=False):
                yield channel.topic, message.log_time, json.loads(message.data)
        except (McapError, EOFError, ValueError, OSError) as err:
            log.info("%s: read up to a truncated end (%s)", path, type(err).__name__)


def load(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Every message of a recording, by topic."""
    out: dict[str, list[dict[str, Any]]] = {}
    for topic, _, msg in read(path):
        out.setdefault(topic, []).append(msg)
    return out


def nan(x: Any) -> float:
    """A recorded number (null = NaN)."""
    return math.nan if x is None else float(x)


def config_of(msgs: dict[str, list[dict[str, Any]]]) -> Any:
    """The recorded configuration as a :class:`bilateral.config.SimConfig`."""
    from bilateral.config import SimConfig, apply

    if not msgs.get("/config"):
        raise ValueError("not a teleop recording: no /config message")
    return apply(SimConfig(), msgs["/config"][0]["config"])


def verify_file(path: str | Path) -> list[dict[str, Any]]:
    """Replay every station recorded in ``path``; one result per side (see :func:`bilateral.replay.verify`)."""
    from bilateral.replay import verify

    msgs = load(path)
    cfg = config_of(msgs)
    out = []
    for side in ("master", "slave"):
        if not msgs.get(f"/{side}/input"):
            continue
        out.append(verify(side, cfg, msgs[f"/{side}/input"], msgs.get(f"/{side}/received", []),
                          msgs.get(f"/{side}/op", []), msgs.get(f"/{side}/state", [])))
    return out
