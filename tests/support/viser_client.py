"""A hostile client that speaks viser's websocket protocol directly (no browser): it claims any
Origin, reads the GUI state the server sends, and sends messages a page would never send."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import Any

import msgspec
import viser
import zstandard
from websockets.sync.client import ClientConnection, connect


def decode_frame(frame: bytes) -> list[dict[str, Any]]:
    """The messages of one server -> client frame (zstd-compressed msgpack, then binary buffers)."""
    inner_len = int.from_bytes(frame[:8], "little")
    comp_len = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + comp_len], max_output_size=inner_len)
    return list(msgspec.msgpack.decode(inner)["messages"])


@contextlib.contextmanager
def client(port: int, origin: str | None) -> Iterator[ClientConnection]:
    """A websocket to the dashboard claiming ``origin`` (None: no Origin header), introduced as a
    browser is (viser builds a client's GUI after its first camera message)."""
    headers = {"Origin": origin} if origin is not None else None
    with connect(
        f"ws://127.0.0.1:{port}",
        subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
        additional_headers=headers,
        open_timeout=10,
        close_timeout=1,  # the server streams at 10 Hz to a client that stopped reading: do not wait 10 s
        max_size=None,
    ) as ws:
        send(
            ws,
            {
                "type": "ViewerCameraMessage",
                "wxyz": (1.0, 0.0, 0.0, 0.0),
                "position": (0.0, 0.0, 1.0),
                "image_height": 800,
                "image_width": 1200,
                "fov": 1.0,
                "near": 0.01,
                "far": 100.0,
                "look_at": (0.0, 0.0, 0.0),
                "up_direction": (0.0, 1.0, 0.0),
            },
        )
        yield ws


def gui_state(ws: ClientConnection, seconds: float = 3.0, until: str | None = None) -> list[dict[str, Any]]:
    """Every message received within ``seconds`` (or until a button labelled ``until`` came)."""
    out: list[dict[str, Any]] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            frame = ws.recv(timeout=max(0.05, end - time.monotonic()))
        except TimeoutError:
            break
        if isinstance(frame, bytes):
            out.extend(decode_frame(frame))
            if until is not None and _button(out, until) is not None:
                break
    return out


def _button(messages: list[dict[str, Any]], text: str) -> str | None:
    for m in messages:
        if m.get("type") == "GuiButtonMessage" and text in str(m.get("props", {}).get("label", "")):
            return str(m["uuid"])
    return None


def find_button(messages: list[dict[str, Any]], text: str) -> str:
    """The uuid of the first button whose label contains ``text``."""
    uuid = _button(messages, text)
    if uuid is None:
        raise AssertionError(f"no button labelled {text!r} among {len(messages)} messages")
    return uuid


def send(ws: ClientConnection, message: dict[str, Any]) -> None:
    ws.send(msgspec.msgpack.encode(message))
