"""`teleop router`: a Zenoh router for setups that need one."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from services.zenoh_setup import add_zenoh_arguments


def run(args: argparse.Namespace) -> int:
    import threading

    from services.signals import stop_on_signals
    from services.zenoh_setup import listen_endpoints, make_config, open_session

    stop = threading.Event()
    stop_on_signals(stop)
    conf = make_config(args, "router")
    session = open_session(conf)
    try:
        listening = ", ".join(map(str, listen_endpoints(conf))) or "nothing (connect only)"
        print(f"teleop router: {session.zid()} listening on {listening}", file=sys.stderr, flush=True)
        stop.wait()
    finally:
        session.close()
    return 0


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    r = sub.add_parser("router", help="run a Zenoh router")
    add_zenoh_arguments(r)
    r.set_defaults(func=run)
