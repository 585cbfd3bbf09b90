"""Stopping on SIGINT and SIGTERM without taking a lock inside the signal handler."""

from __future__ import annotations

import _thread
import signal
import threading
from types import FrameType


def stop_on_signals(event: threading.Event, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> None:
    """Set ``event`` when one of ``signals`` arrives.

    Python runs a signal handler on the main thread between two bytecodes, which may be inside
    ``event.wait()`` while that thread holds the event's lock; ``event.set()`` in the handler then waits
    for the lock its own thread holds, for ever (found: a ``teleop router`` stopped just after it
    started never exited). The handler hands the ``set`` to a new thread and returns, so the
    interrupted wait goes on, lets the lock go, and is woken.
    """

    def handler(signum: int, frame: FrameType | None) -> None:
        _thread.start_new_thread(event.set, ())

    for s in signals:
        signal.signal(s, handler)
