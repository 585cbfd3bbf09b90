"""`teleop router`: a Zenoh router for setups that need one."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from services.zenoh_setup import add_zenoh_arguments


def run(args: argparse.Namespace) -> int:
    import signal
    import threading

    from services.zenoh_setup import make_config, open_session

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    session = open_session(make_config(args, "router"))
    try:
        print(f"teleop router: {session.zid()} listening on {args.listen or ['tcp/127.0.0.1:7446']}",
              file=sys.stderr, flush=True)
        stop.wait()
    finally:
        session.close()
    return 0


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    r = sub.add_parser("router", help="run a Zenoh router")
    add_zenoh_arguments(r)
    r.set_defaults(func=run)
