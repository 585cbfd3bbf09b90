"""Writing recordings: an MCAP file, the writer (a thread, or a process of its own, never in the
loop's way), the :class:`Recorder` stations and ``teleop record`` put messages into, and a
simulation written as a recording."""

from __future__ import annotations

import errno
import json
import logging
import os
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bilateral.record import columns

from .schema import SCHEMAS, TOPICS, _dumps, encode, header, tick_messages

log = logging.getLogger("teleop.recording")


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
