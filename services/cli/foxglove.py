"""`teleop foxglove`: the live rig in Foxglove (a Foxglove WebSocket server)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from services.zenoh_setup import add_zenoh_arguments


def run(args: argparse.Namespace) -> int:
    import threading

    from services.signals import stop_on_signals

    try:
        from services.foxglove_live import serve
    except ImportError as err:
        print(
            f"teleop foxglove: needs the foxglove-sdk package ({err.name}): pip install 'bilateral-teleop[foxglove]' "
            "(or pip install foxglove-sdk)",
            file=sys.stderr,
        )
        return 2
    from services.cli.common import warn_beyond_loopback
    from services.zenoh_setup import tool_session

    stop = threading.Event()
    stop_on_signals(stop)
    session = tool_session(args)

    def ready(port: int) -> None:
        print(
            f"teleop foxglove: ws://{args.host}:{port} (rig {args.rig!r}); in Foxglove: Open connection → "
            f"Foxglove WebSocket → ws://{args.host}:{port}, then Import layout docs/foxglove-layout.json",
            flush=True,
        )
        warn_beyond_loopback(
            "foxglove", args.host, "the protocol", "anyone who can reach it can change gains and delay"
        )

    try:
        serve(session, args.rig, args.host, args.port, stop, ready)
    except RuntimeError as err:  # the port is taken, or the address is not ours
        print(f"teleop foxglove: cannot listen on {args.host}:{args.port}: {err}", file=sys.stderr)
        return 1
    finally:
        session.close()
    return 0


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    fg = sub.add_parser(
        "foxglove",
        help="the live rig in Foxglove: telemetry, status and a 3D scene; gains, delay and coupling as parameters",
    )
    fg.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback only)")
    fg.add_argument("--port", type=int, default=8765, help="port (0: any free one; default 8765)")
    add_zenoh_arguments(fg)
    fg.set_defaults(func=run)
