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
writer of its own (a process at a station, ``Recorder(process=True)``; a thread for ``teleop record``),
drops counted (and written into the file), chunks flushed at least every second (a
SIGKILL loses at most that, and the file still reads: :func:`read`), a full disk or an unwritable path
is one warning line and the producer carries on.
"""

from __future__ import annotations

import collections
import errno
import json
import logging
import math
import os
import queue
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from bilateral.record import FIELDS, OPTIONAL_FIELDS, columns
from bilateral.sample import FIELDS as SAMPLE_FIELDS
from bilateral.sample import INT_FIELDS as SAMPLE_INT_FIELDS

log = logging.getLogger("teleop.recording")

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


def create(path: Path, overwrite: bool = False) -> Any:
    """Open ``path`` to write a recording: a new file (an existing one is refused unless
    ``overwrite``), and never through a symbolic link (the last component or a parent replaced by
    one is refused), so a recording cannot be aimed at another file."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
    flags |= os.O_TRUNC if overwrite else os.O_EXCL
    if path.parent.resolve() != path.parent.absolute():
        raise FileExistsError(f"{path.parent} is reached through a symbolic link; give the real folder")
    try:
        fd = os.open(path, flags, 0o644)
    except FileExistsError:
        raise FileExistsError(f"{path} exists: give another name, or --overwrite to replace it") from None
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise FileExistsError(f"{path} is a symbolic link: a recording is never written through one") from None
        raise
    return os.fdopen(fd, "wb")


def unique(path: Path) -> Path:
    """``path``, or ``stem_2``, ``stem_3``, ... that does not exist yet (two recorders started in the
    same second get two files; :func:`create` then claims it race-free)."""
    k = 1
    out = path
    while out.exists() or out.is_symlink():
        k += 1
        out = path.with_name(f"{path.stem}_{k}{path.suffix}")
    return out


class McapFile:
    """One MCAP file being written (JSON channels registered as used); not thread-safe."""

    def __init__(self, path: Path, overwrite: bool = False) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = path
        self._f = create(path, overwrite)
        self._w = Writer(self._f, chunk_size=512 * 1024, compression=CompressionType.ZSTD)
        self._w.start(profile="", library="teleop")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq = 0

    def write(self, topic: str, log_ns: int, msg: dict[str, Any], is_clean: bool = False) -> None:
        ch = self._channels.get(topic)
        if ch is None:
            schema_name = TOPICS.get(topic, "teleop.Event")
            sid = self._schemas.get(schema_name)
            if sid is None:
                sid = self._w.register_schema(schema_name, "jsonschema", json.dumps(SCHEMAS[schema_name]).encode())
                self._schemas[schema_name] = sid
            ch = self._channels[topic] = self._w.register_channel(topic, "json", sid)
        self._seq += 1
        data = _dumps(msg).encode() if is_clean else encode(msg)
        self._w.add_message(ch, log_time=log_ns, data=data, publish_time=log_ns, sequence=self._seq)

    def flush(self) -> None:
        self._w.flush()  # type: ignore[no-untyped-call]

    def tell(self) -> int:
        return int(self._f.tell())

    def close(self) -> None:
        try:
            self._w.finish()  # type: ignore[no-untyped-call]
        finally:
            self._f.close()


class _Writer:
    """The writing side (in a thread or in its own process): items in, MCAP files out."""

    def __init__(
        self, base: Path, first: dict[str, Any], split_bytes: int, flush_s: float, overwrite: bool = False
    ) -> None:
        self.base, self.first, self.split_bytes, self.flush_s = base, first, split_bytes, flush_s
        self.overwrite = overwrite
        self.files: list[Path] = []
        self.error = ""
        self.bytes = 0
        self._file: McapFile | None = None
        self.dropped = 0  # told by the producer with each stats message
        self.high_water = 0
        self._open()

    def _path(self) -> Path:
        if not self.split_bytes:
            return self.base
        return self.base.with_name(f"{self.base.stem}_{len(self.files):03d}{self.base.suffix or '.mcap'}")

    def _open(self) -> None:
        try:
            path = self._path()
            if path.parent and not path.parent.exists():
                path.parent.mkdir(parents=True, exist_ok=True)
            self._file = McapFile(path, self.overwrite)
            self.files.append(path)
            self._file.write("/config", time.monotonic_ns(), self.first)
        except (OSError, ImportError) as err:
            self._fail(err)

    def _fail(self, err: BaseException) -> None:
        if not self.error:
            self.error = f"recording to {self.base} stopped: {err}"
            log.warning("%s; the station keeps running", self.error)
        self._file = None

    def stats(self, final: bool = False) -> dict[str, Any]:
        return {"dropped": self.dropped, "queue_high_water": self.high_water, "bytes": self.bytes, "final": final}

    def run(self, get: Callable[[float], Any], report: Callable[[_Writer], None]) -> None:
        """Write items from ``get(timeout)`` (None ends, "flush" is a timeout) until the end."""
        last_flush = time.monotonic()
        while True:
            item = get(self.flush_s)
            f = self._file
            try:
                if item is None:
                    if f is not None:
                        f.write("/recorder", time.monotonic_ns(), self.stats(final=True))
                        f.close()
                        self.bytes = f.path.stat().st_size
                    report(self)
                    return
                if f is not None and item != "flush":
                    kind = item[0]
                    if kind == "msg":
                        f.write(item[1], item[2], item[3])
                    elif kind == "ticks":
                        _, side, ticks, (late_s, compute_s), batch = item
                        rows = columns(ticks)
                        rows["late_s"], rows["compute_s"] = late_s, compute_s  # the loop's timing per tick
                        for topic, ns, msg in tick_messages(side, rows, *batch):
                            f.write(topic, ns, msg, is_clean=True)
                    elif kind == "counts":
                        self.dropped, self.high_water = item[1], item[2]
                now = time.monotonic()
                if f is not None and now - last_flush >= self.flush_s:
                    last_flush = now
                    f.write("/recorder", time.monotonic_ns(), self.stats())
                    f.flush()
                    self.bytes = f.tell()
                    if self.split_bytes and self.bytes > self.split_bytes:
                        f.close()
                        self._open()
                    report(self)
            except (OSError, ValueError) as err:  # a full disk, a closed file: say so once, go on
                self._fail(err)
                report(self)


def _process_main(
    q: Any,
    status: Any,
    base: str,
    first: dict[str, Any],
    split_bytes: int,
    flush_s: float,
    parent: int,
    overwrite: bool,
) -> None:
    """The writer process: takes items from ``q`` until None, or until its station is gone."""
    import queue as _queue

    def get(timeout: float) -> Any:
        try:
            return q.get(timeout=timeout)
        except _queue.Empty:
            return None if os.getppid() != parent else "flush"  # the station was killed: close the file

    def report(w: _Writer) -> None:
        try:
            while True:
                status.get_nowait()
        except Exception:
            pass
        status.put({"bytes": w.bytes, "error": w.error, "files": [str(p) for p in w.files]})

    w = _Writer(Path(base), first, split_bytes, flush_s, overwrite)
    report(w)
    w.run(get, report)


class Recorder:
    """A recording behind a bounded queue. :meth:`put` never blocks and never raises.

    Args:
        path: The file (with ``split_mb``: its stem gets ``_000``, ``_001``, ... as it rotates).
        first: The ``/config`` message.
        max_items: Queue bound (items are batches of ticks or single messages).
        split_mb: Start a new file past this size (each new file starts with ``/config`` again).
        flush_s: The longest a written message waits in the writer before it reaches the file.
        process: Write from a process of its own (a station: its control loop then shares the
            interpreter with nothing but the pickling of a batch); else from a thread.
    """

    def __init__(
        self,
        path: str | Path,
        first: dict[str, Any],
        max_items: int = 4096,
        split_mb: float = 0.0,
        flush_s: float = 0.5,
        process: bool = False,
        overwrite: bool = False,
    ) -> None:
        self.base = Path(path)
        self.dropped = 0  # messages (a dropped batch counts its ticks' messages)
        self.high_water = 0
        self._last_counts = (0, 0)
        self._info: dict[str, Any] = {"bytes": 0, "error": "", "files": [str(self.base)]}
        split_bytes = int(split_mb * 1e6)
        if process:
            import multiprocessing as mp

            ctx = mp.get_context("spawn")
            self._q: Any = ctx.Queue(maxsize=max_items)
            self._status: Any = ctx.Queue(maxsize=4)
            self._proc: Any = ctx.Process(
                target=_process_main,
                name="recorder",
                daemon=True,
                args=(self._q, self._status, str(self.base), first, split_bytes, flush_s, os.getpid(), overwrite),
            )
            self._proc.start()
            self._thread = None
        else:
            self._q = queue.Queue(maxsize=max_items)
            self._status = None
            self._proc = None
            self._writer = _Writer(self.base, first, split_bytes, flush_s, overwrite)
            self._thread = threading.Thread(target=self._thread_main, name="recorder", daemon=True)
            self._thread.start()

    def _thread_main(self) -> None:
        def get(timeout: float) -> Any:
            try:
                return self._q.get(timeout=timeout)
            except queue.Empty:
                return "flush"

        def report(w: _Writer) -> None:
            self._info = {"bytes": w.bytes, "error": w.error, "files": [str(p) for p in w.files]}

        report(self._writer)
        self._writer.run(get, report)

    # ----- producer side -----
    def put(self, topic: str, log_ns: int, msg: dict[str, Any]) -> None:
        self._offer(("msg", topic, log_ns, msg), 1)

    def put_ticks(
        self, side: str, ticks: list[list[float]], timing: tuple[list[float], list[float]], batch: tuple[Any, ...]
    ) -> None:
        """A batch of ticks (the record's, as :meth:`bilateral.record.Record.take` hands them over,
        the loop's lateness and compute time per tick, and the TickLog batch), expanded by the writer."""
        self._offer(("ticks", side, ticks, timing, batch), 5 * len(batch[0]))

    def _offer(self, item: Any, weight: int) -> None:
        if self.error:
            self.dropped += weight
            return
        try:
            self._q.put_nowait(item)
            self.high_water = max(self.high_water, self._q.qsize())
        except queue.Full:
            self.dropped += weight
        counts = (self.dropped, self.high_water)
        if counts != self._last_counts:  # the file says how many were dropped
            self._last_counts = counts
            try:
                self._q.put_nowait(("counts", *counts))
            except queue.Full:
                pass

    def _poll(self) -> None:
        if self._status is None:
            return
        try:
            while True:
                self._info = self._status.get_nowait()
        except Exception:
            pass

    @property
    def error(self) -> str:
        self._poll()
        return str(self._info.get("error", ""))

    @property
    def files(self) -> list[Path]:
        self._poll()
        return [Path(p) for p in self._info.get("files", [])]

    def status(self) -> dict[str, Any]:
        self._poll()
        files = self._info.get("files") or [str(self.base)]
        return {
            "file": files[-1],
            "dropped": self.dropped,
            "queue_high_water": self.high_water,
            "bytes": self._info.get("bytes", 0),
            "error": self._info.get("error", ""),
        }

    def close(self, timeout_s: float = 15.0) -> None:
        """Write what is queued, the final counts, and close the file."""
        for item in (("counts", self.dropped, self.high_water), None):
            try:
                self._q.put(item, timeout=timeout_s)
            except queue.Full:
                self.dropped += 1
        if self._thread is not None:
            self._thread.join(timeout_s)
        if self._proc is not None:
            self._proc.join(timeout_s)
            self._poll()


def write_simulation(
    path: str | Path,
    config: dict[str, Any],
    dt_s: float,
    records: dict[str, dict[str, list[float]]],
    logs: dict[str, Any],
    events: list[dict[str, Any]] | None = None,
    overwrite: bool = False,
) -> Path:
    """A finished simulation as one recording (both stations; no queue: nothing is real time)."""
    path = Path(path)
    f = McapFile(path, overwrite)
    try:
        f.write("/config", 0, header(["master", "slave"], config, dt_s, "simulation"))
        for ev in events or []:
            f.write("/events", int(ev["t_s"] * 1e9), ev)
        for side in ("master", "slave"):
            for topic, ns, msg in tick_messages(side, records[side], *logs[side].take()):
                f.write(topic, ns, msg, is_clean=True)
        f.write("/recorder", 0, {"dropped": 0, "queue_high_water": 0, "bytes": f.tell(), "final": True})
    finally:
        f.close()
    return path


#: Bounds on what a file may make this process hold (hostile files: a 34.8 kB file once held one
#: 1 GiB message). The writer's chunks are 512 kB and a message is about a kilobyte.
MAX_CHUNK_BYTES = 64 * 2**20
MAX_MESSAGE_BYTES = 4 * 2**20
MAX_EXPANSION = 200  # decompressed bytes per file byte, over the whole file (JSON compresses ~10x)


def conforms(schema: dict[str, Any], x: Any, depth: int = 0) -> bool:
    """``x`` has the shape ``schema`` (the subset of JSON Schema :data:`SCHEMAS` uses) says."""
    if depth > 8:
        return False
    kinds = schema.get("type")
    if kinds is not None:
        kinds = kinds if isinstance(kinds, list) else [kinds]
        ok = {
            "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
            "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
            "string": lambda v: isinstance(v, str),
            "boolean": lambda v: isinstance(v, bool),
            "null": lambda v: v is None,
            "object": lambda v: isinstance(v, dict),
            "array": lambda v: isinstance(v, list),
        }
        if not any(ok[k](x) for k in kinds):
            return False
    if "enum" in schema and x not in schema["enum"]:
        return False
    if isinstance(x, dict):
        if any(k not in x for k in schema.get("required", ())):
            return False
        props = schema.get("properties", {})
        return all(conforms(props[k], v, depth + 1) for k, v in x.items() if k in props)
    if isinstance(x, list) and "items" in schema:
        return all(conforms(schema["items"], v, depth + 1) for v in x)
    return True


class Malformed(ValueError):
    """A recording this process will not read further (one line says why)."""


def read(
    path: str | Path, topics: set[str] | None = None, dropped: collections.Counter[str] | None = None
) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log time ns, message) in file order.

    A truncated file (a killed writer) yields what it holds and stops. A message that is not JSON,
    or does not have its channel's schema, is skipped and counted in ``dropped`` (by topic).

    Raises:
        Malformed: The file would make this process hold more than :data:`MAX_CHUNK_BYTES` at once,
            :data:`MAX_MESSAGE_BYTES` in one message, or :data:`MAX_EXPANSION` times its size in all.
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Chunk, Message, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    path = Path(path)
    budget = MAX_EXPANSION * max(path.stat().st_size, 1) + MAX_CHUNK_BYTES
    channels: dict[int, str] = {}
    schemas: dict[int, str] = {}
    with open(path, "rb") as fh:
        reader = StreamReader(fh, emit_chunks=True, validate_crcs=True, record_size_limit=MAX_CHUNK_BYTES)
        try:
            for record in reader.records:
                if isinstance(record, Chunk):
                    if record.uncompressed_size > MAX_CHUNK_BYTES or record.uncompressed_size > budget:
                        raise Malformed(
                            f"a chunk of {record.uncompressed_size} bytes: more than this reader holds "
                            f"(at most {MAX_CHUNK_BYTES} at once, {MAX_EXPANSION} x the file in all)"
                        )
                    budget -= record.uncompressed_size
                    inner = breakup_chunk(record, validate_crc=True)
                else:
                    inner = [record]
                for r in inner:
                    if isinstance(r, Schema):
                        schemas[r.id] = r.name
                    elif isinstance(r, Channel):
                        channels[r.id] = r.topic
                    elif isinstance(r, Message):
                        topic = channels.get(r.channel_id)
                        if topic is None or (topics and topic not in topics):
                            continue
                        msg = _message(topic, r.data)
                        if msg is None:
                            if dropped is not None:
                                dropped[topic] += 1
                            continue
                        yield topic, r.log_time, msg
        except (McapError, EOFError, OSError, struct.error) as err:
            log.info("%s: read up to a truncated end (%s)", path, type(err).__name__)
        except ValueError as err:
            if isinstance(err, Malformed):
                raise
            log.info("%s: read up to a truncated end (%s)", path, type(err).__name__)


def _message(topic: str, data: bytes) -> dict[str, Any] | None:
    """A message's JSON if it has its topic's schema, else None."""
    if len(data) > MAX_MESSAGE_BYTES:
        raise Malformed(f"a message of {len(data)} bytes on {topic}: more than {MAX_MESSAGE_BYTES}")
    try:
        msg = json.loads(data)
    except (ValueError, RecursionError):
        return None
    schema = SCHEMAS.get(TOPICS.get(topic, "teleop.Event"))
    return msg if isinstance(msg, dict) and (schema is None or conforms(schema, msg)) else None


def load(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Every message of a recording, by topic (malformed ones left out, with one warning line)."""
    out: dict[str, list[dict[str, Any]]] = {}
    dropped: collections.Counter[str] = collections.Counter()
    for topic, _, msg in read(path, dropped=dropped):
        out.setdefault(topic, []).append(msg)
    if dropped:
        log.warning(
            "%s: %d malformed messages left out (%s)",
            path,
            sum(dropped.values()),
            ", ".join(f"{k} {v}" for k, v in dropped.most_common(4)),
        )
    return out


def config_of(msgs: dict[str, list[dict[str, Any]]]) -> Any:
    """The recorded configuration as a :class:`bilateral.config.SimConfig`."""
    from bilateral.config import SimConfig, apply

    if not msgs.get("/config"):
        raise ValueError("not a teleop recording: no /config message")
    first = msgs["/config"][0]
    config = first["config"]
    if first.get("mode") == "recorder":  # teleop record: each station's own header, as config.show gave it
        own = [
            config[s]["config"]
            for s in ("master", "slave")
            if isinstance(config.get(s), dict) and isinstance(config[s].get("config"), dict)
        ]
        if not own:
            raise ValueError("a network recording whose stations' configurations could not be read")
        config = own[0]
    cfg = apply(SimConfig(), config)
    dt = first.get("dt_s")
    # the period the recording ran at is the header's (a station at 1 kHz recorded before its
    # configuration carried its own period said 0.005 s there)
    if isinstance(dt, (int, float)) and not isinstance(dt, bool) and dt > 0 and dt != cfg.dt_s:
        cfg = apply(cfg, {"dt_s": float(dt)})
    return cfg


def verify_file(path: str | Path) -> list[dict[str, Any]]:
    """Replay every station recorded in ``path``; one result per side (see :func:`bilateral.replay.verify`)."""
    from bilateral.replay import verify

    msgs = load(path)
    cfg = config_of(msgs)
    if msgs["/config"][0].get("mode") == "recorder":
        raise ValueError(
            "a network recording (teleop record) holds telemetry, not each station's inputs: "
            "replay --verify needs a station's own recording (teleop master|slave --record)"
        )
    out = []
    for side in ("master", "slave"):
        if not msgs.get(f"/{side}/input"):
            continue
        out.append(
            verify(
                side,
                cfg,
                msgs[f"/{side}/input"],
                msgs.get(f"/{side}/received", []),
                msgs.get(f"/{side}/op", []),
                msgs.get(f"/{side}/state", []),
            )
        )
    return out
