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

The package: :mod:`.schema` (the channels and the message forms), :mod:`.writer` (files, the
writer, :class:`Recorder`), :mod:`.reader` (reading, bounded), :mod:`.verify` (replay --verify).
"""

from .reader import MAX_CHUNK_BYTES, MAX_EXPANSION, MAX_MESSAGE_BYTES, Malformed, config_of, conforms, load, read
from .schema import SCHEMAS, TOPICS, clean, encode, header, tick_messages
from .verify import verify_file
from .writer import McapFile, Recorder, create, unique, write_simulation

__all__ = [
    "MAX_CHUNK_BYTES",
    "MAX_EXPANSION",
    "MAX_MESSAGE_BYTES",
    "SCHEMAS",
    "TOPICS",
    "Malformed",
    "McapFile",
    "Recorder",
    "clean",
    "config_of",
    "conforms",
    "create",
    "encode",
    "header",
    "load",
    "read",
    "tick_messages",
    "unique",
    "verify_file",
    "write_simulation",
]
