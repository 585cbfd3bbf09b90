"""Reading recordings, hostile until bounded: the file's chunks, messages and expansion capped, every
message checked against its channel's schema; the configuration a recording ran."""

from __future__ import annotations

import collections
import json
import logging
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .schema import SCHEMAS, TOPICS

log = logging.getLogger("teleop.recording")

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
