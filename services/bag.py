"""`teleop record`: one rig's traffic from the Zenoh network into rotating MCAP files, like a bag recorder.

It subscribes to the rig's telemetry (per-tick station state), both sample directions (every control
sample, with the sender's stamp and this recorder's arrival stamp), and the stations' events (scenario,
link, watchdog, gains/coupling/delay changes, drops, and every control request with its reply and
sender). The file starts with both stations' full configuration (``config.show``), the software
version and the host. Nothing here can slow a station: it only listens.
"""

from __future__ import annotations

import collections
import logging
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from bilateral.sample import FIELDS as SAMPLE_FIELDS
from bilateral.sample import values
from protocol import keys
from protocol.messages import ControlSample, DecodeError, Event, Telemetry
from services.recording import Recorder, header, unique
from services.signals import stop_on_signals
from services.zenoh_setup import undeclare_all

log = logging.getLogger("teleop.record")


class Sink(Protocol):
    """Where the messages go: a :class:`services.recording.Recorder` (a file), or a live viewer's
    channels (:mod:`services.foxglove_live`)."""

    def put(self, topic: str, log_ns: int, msg: dict[str, Any]) -> None: ...


class BagRecorder:
    """Callbacks from Zenoh into a :class:`Sink` (a recorder is thread-safe by its queue)."""

    def __init__(self, recorder: Sink) -> None:
        self.rec = recorder
        self.ticks = {"master": 0, "slave": 0}
        self.last_ns = {"master": 0, "slave": 0}  # each station's newest state log time
        self.got: collections.Counter[str] = collections.Counter()  # messages recorded, by kind
        self.bad = 0

    def on_telemetry(self, zs: Any) -> Telemetry | None:
        """Record one telemetry sample; the decoded batch (None: malformed, counted)."""
        try:
            tm = Telemetry.decode(zs.payload.to_bytes())
            ns = time.monotonic_ns()
            names = list(tm.channels)
            n = len(tm.channels[names[0]]) if names else 0
            t = tm.channels.get("t_s")
            for i in range(n):
                msg = {"tick": self.ticks[tm.side], **{k: float(tm.channels[k][i]) for k in names}}
                self.ticks[tm.side] += 1
                # a batch arrives at once; each tick is logged at its own time before the arrival
                back = float(t[-1] - t[i]) if t is not None else 0.0
                at = ns - int(back * 1e9) if 0.0 <= back < 1.0 else ns
                at = self.last_ns[tm.side] = max(at, self.last_ns[tm.side] + 1)  # in order, whatever the jitter
                self.rec.put(f"/{tm.side}/state", at, msg)
            self.got[f"{tm.side} ticks"] += n
            return tm
        except (DecodeError, KeyError, ValueError):
            self.bad += 1
            return None

    def on_sample(self, zs: Any) -> None:
        try:
            arrived = time.monotonic()
            c = ControlSample.decode(zs.payload.to_bytes())
            side = "master" if str(zs.key_expr).endswith("/m2s") else "slave"
            msg = {"tick": c.seq, **dict(zip(SAMPLE_FIELDS, values(c), strict=True)), "arrived_s": arrived}
            self.rec.put(f"/{side}/sent", int(arrived * 1e9), msg)
            self.got["m2s samples" if side == "master" else "s2m samples"] += 1
        except (DecodeError, ValueError):
            self.bad += 1

    def on_event(self, zs: Any) -> None:
        try:
            ev = Event.decode(zs.payload.to_bytes())
            if ev.kind == "request":  # recorded as a station records its own: /requests
                self.rec.put("/requests", time.monotonic_ns(), {"side": ev.side, **ev.detail, "t_s": ev.t_s})
                self.got["requests"] += 1
            else:
                self.rec.put("/events", time.monotonic_ns(), ev.as_dict())
                self.got["events"] += 1
        except (DecodeError, ValueError, AttributeError):
            self.bad += 1


#: How often `teleop record` says how far it is.
PROGRESS_EVERY_S = 10.0
#: Files split past this size unless told otherwise (one file of 21 minutes was 154 MB).
DEFAULT_SPLIT_MB = 100.0

#: What a recording of a live rig always holds; one that lacks any is said so (an access rule, a
#: key, a station that never ran), never left silent.
EXPECTED = ("master ticks", "slave ticks", "m2s samples", "s2m samples", "events")


def record(
    session: Any,
    rig: str,
    out_dir: str,
    split_mb: float,
    stop: threading.Event,
    duration_s: float = 0.0,
    got: collections.Counter[str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[Path]:
    """Record until ``stop`` (or ``duration_s``); the files written (``got``: what was recorded;
    ``progress``: a line per file started and every :data:`PROGRESS_EVERY_S`)."""
    from protocol.client import ask

    configs: dict[str, Any] = {}
    for side in keys.SIDES:
        r = ask(session, rig, side, "config.show", timeout_s=2.0)
        configs[side] = r.data if r.ok else {"error": r.error}
    first = header(
        [s for s in keys.SIDES if "error" not in configs[s]],
        configs,
        next((c["dt_s"] for c in configs.values() if "dt_s" in c), 0.0),
        "recorder",
        rig,
    )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = unique(out / f"{rig}_{time.strftime('%Y%m%d-%H%M%S')}.mcap")  # two recorders: two files
    rec = Recorder(path, first, max_items=100_000, split_mb=split_mb)
    bag = BagRecorder(rec)
    subs = [
        session.declare_subscriber(keys.telemetry(rig), bag.on_telemetry),
        session.declare_subscriber(keys.samples(rig, "m2s"), bag.on_sample),
        session.declare_subscriber(keys.samples(rig, "s2m"), bag.on_sample),
        session.declare_subscriber(keys.events(rig), bag.on_event),
    ]
    t0 = time.monotonic()
    shown, last_line = 0, t0
    try:
        while not stop.is_set() and (duration_s <= 0 or time.monotonic() - t0 < duration_s):
            stop.wait(0.2)
            if progress is None:
                continue
            files = rec.files
            for f in files[shown:]:  # one line per file as it starts
                progress(f"writing {f}")
            shown = max(shown, len(files))
            now = time.monotonic()
            if now - last_line >= PROGRESS_EVERY_S:
                last_line = now
                st = rec.status()
                progress(
                    f"{now - t0:.0f} s, {st['bytes'] / 1e6:.1f} MB in {max(1, len(files))} file(s); "
                    + ", ".join(f"{bag.got[k]} {k}" for k in EXPECTED[:2])
                    + (f"; {st['dropped']} dropped" if st["dropped"] else "")
                )
    finally:
        undeclare_all(subs)
        rec.close()
    if rec.error:
        log.warning("%s", rec.error)
    if got is not None:
        got.update(bag.got)
    return rec.files


def run(args: Any) -> int:
    from services.zenoh_setup import tool_session

    stop = threading.Event()
    stop_on_signals(stop)
    session = tool_session(args)
    got: collections.Counter[str] = collections.Counter()
    try:
        split = DEFAULT_SPLIT_MB if args.split_mb is None else args.split_mb

        def say(line: str) -> None:
            print(f"teleop record: {line}", file=sys.stderr, flush=True)

        files = record(session, args.rig, args.out, split, stop, args.duration or 0.0, got, say)
    finally:
        session.close()
    for f in files:
        print(f"recorded {f}")
    print("recorded " + ", ".join(f"{got[k]} {k}" for k in (*EXPECTED, "requests")))
    sender = {"m2s": "master", "s2m": "slave", "events": "master` and `teleop slave"}
    for k in EXPECTED:
        if not got[k]:
            kind = k.split()[0]
            print(
                f"teleop record: no {k} arrived: is `teleop {sender.get(kind, kind)}` running on rig {args.rig!r}, "
                "and may this identity subscribe to its keys (deploy/secure: use recorder.json5)?",
                file=sys.stderr,
            )
    return 0
