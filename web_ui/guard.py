"""The browser is a client like any other: what it may send the dashboard is bounded here.

Viser (1.1) accepts a websocket from a page of any origin, and applies any property a client puts
in a ``GuiUpdateMessage`` to the server's handle: ``{"update_cb": []}`` on the STOP button removed
its callback for every viewer, and a page of another origin could steer the rig. Two small,
upstream-shaped wrappers close that, each a hook viser could offer itself:

* :func:`origin_check`: the websocket handshake of a page whose ``Origin`` is not one of the
  dashboard's own (configurable) is refused with 403 before any GUI state is sent;
* :func:`message_filter`: of the messages a client sends, only what the project's page sends
  passes (a control's ``value``, the hand's transform, the camera); everything else, and a value
  of an unexpected type or size, is dropped and counted.

Both are installed by :func:`make_server` around the ``ViserServer`` it builds (viser binds in its
constructor) and are process-wide for viser's message handling: the dashboard is the only viser
server in its process.
"""

from __future__ import annotations

import contextlib
import http
import threading
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from typing import Any

#: Client -> server messages the dashboard's page sends, and what else each may carry.
ALLOWED = {
    "GuiUpdateMessage",  # a control's new value (checked below)
    "TransformControlsUpdateMessage",  # the operator's hand, dragged in the 3D view
    "TransformControlsDragStartMessage",
    "TransformControlsDragEndMessage",
    "ViewerCameraMessage",  # the browser's camera (display only)
}
MAX_VALUE_CHARS = 256


class Guard:
    """What the wrappers refused, for the dashboard's status line and the tests."""

    def __init__(self, origins: Iterable[str]) -> None:
        self.origins = {o.rstrip("/").lower() for o in origins}
        self.refused_origins: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self._lock = threading.Lock()

    def origin_ok(self, origin: str | None) -> bool:
        ok = origin is not None and origin.rstrip("/").lower() in self.origins
        if not ok:
            with self._lock:
                self.refused_origins[str(origin)[:80]] += 1
        return ok

    def message_ok(self, message: Any, count: bool = True) -> bool:
        name = type(message).__name__
        ok = name in ALLOWED and (name != "GuiUpdateMessage" or value_only(getattr(message, "updates", None)))
        if not ok and count:
            with self._lock:
                self.dropped[name] += 1
        return ok


def value_only(updates: Any) -> bool:
    """A control's update as the page sends it: ``{"value": v}``, v a number, bool, short string, or
    a short flat list of those (never a callback list, a props field, anything else)."""
    if not isinstance(updates, dict) or set(updates) != {"value"}:
        return False
    v = updates["value"]
    scalars = (bool, int, float, str)
    if isinstance(v, (list, tuple)):
        return len(v) <= 16 and all(isinstance(x, scalars) and not isinstance(x, str) for x in v)
    return isinstance(v, scalars) and (not isinstance(v, str) or len(v) <= MAX_VALUE_CHARS)


def default_origins(host: str, port: int, extra: Iterable[str] = ()) -> set[str]:
    """The dashboard's own origins: loopback by name and address, the bound host, and ``extra``."""
    hosts = {"127.0.0.1", "localhost", "[::1]"}
    if host not in ("0.0.0.0", "::", ""):
        hosts.add(f"[{host}]" if ":" in host else host)
    return {f"http://{h}:{port}" for h in hosts} | {o for o in extra}


#: A plain HTTP route beside viser's: (path with query, headers, the dashboard's origins) ->
#: (status, content type, body), or None for a path it does not serve.
HttpRoute = Callable[[str, Any, set[str]], "tuple[int, str, bytes] | None"]


@contextlib.contextmanager
def origin_check(
    guard: Guard, origins_for_port: Callable[[int], set[str]], route: HttpRoute | None = None
) -> Iterator[None]:
    """While the block runs (viser's constructor binds its server), every websocket server started
    refuses an upgrade from another origin. The allowed set is made for the port actually tried.
    ``route`` answers the plain HTTP paths it serves (the gamepad page) before viser's own."""
    import websockets.asyncio.server as ws_server
    from websockets.datastructures import Headers
    from websockets.http11 import Response

    original = ws_server.serve

    def serve(handler: Any, host: Any = None, port: Any = None, **kw: Any) -> Any:
        inner = kw.get("process_request")

        def process_request(connection: Any, request: Any) -> Any:
            if request.headers.get("Upgrade", "").lower() == "websocket":
                guard.origins = {o.lower() for o in origins_for_port(int(port))}
                if not guard.origin_ok(request.headers.get("Origin")):
                    return Response(
                        http.HTTPStatus.FORBIDDEN,
                        "Forbidden",
                        Headers(),
                        b"this dashboard accepts its own pages only (see --allow-origin)\n",
                    )
            elif route is not None:
                answer = route(request.path, request.headers, {o.lower() for o in origins_for_port(int(port))})
                if answer is not None:
                    status, ctype, body = answer
                    headers = Headers([("Content-Type", ctype), ("Cache-Control", "no-store")])
                    return Response(status, http.HTTPStatus(status).phrase, headers, body)
            return inner(connection, request) if inner is not None else None

        kw["process_request"] = process_request
        return original(handler, host, port, **kw)

    ws_server.serve = serve  # type: ignore[assignment,misc]
    try:
        yield
    finally:
        ws_server.serve = original  # type: ignore[misc]


def message_filter(guard: Guard) -> None:
    """Let only :data:`ALLOWED` client messages reach viser's handlers (process-wide, idempotent)."""
    from viser.infra import _infra

    cls = _infra.WebsockMessageHandler
    original = getattr(cls, "_teleop_unguarded", cls._handle_incoming_message)

    async def guarded(self: Any, client_id: Any, message: Any) -> None:
        # every message reaches the server's handler and its client's: counted once, dropped in both
        if guard.message_ok(message, count=isinstance(self, _infra.WebsockServer)):
            await original(self, client_id, message)

    cls._teleop_unguarded = original  # type: ignore[attr-defined]
    cls._handle_incoming_message = guarded  # type: ignore[method-assign]


def make_server(
    host: str, port: int, extra_origins: Iterable[str] = (), route: HttpRoute | None = None, **kw: Any
) -> tuple[Any, Guard]:
    """A ``viser.ViserServer`` on ``host:port`` behind both wrappers (and ``route``), and its :class:`Guard`."""
    import viser

    guard = Guard(default_origins(host, port, extra_origins))
    message_filter(guard)
    with origin_check(guard, lambda p: default_origins(host, p, extra_origins), route):
        server = viser.ViserServer(host=host, port=port, **kw)
    return server, guard
