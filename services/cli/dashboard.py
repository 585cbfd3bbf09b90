"""`teleop dashboard`: the live web dashboard."""

from __future__ import annotations

import argparse
from typing import Any

from services.zenoh_setup import add_zenoh_arguments


def run(args: argparse.Namespace) -> int:
    import signal

    from services.cli.common import warn_beyond_loopback
    from services.zenoh_setup import make_config, open_session
    from web_ui.dashboard import Dashboard

    session = open_session(make_config(args, "tool"))
    try:
        dash = Dashboard(session, args.rig, host=args.host, port=args.port, allow_origins=args.allow_origin or ())
        signal.signal(signal.SIGTERM, lambda *_: dash.stop_event.set())
        signal.signal(signal.SIGINT, lambda *_: dash.stop_event.set())
        shown = "127.0.0.1" if args.host in ("127.0.0.1", "localhost") else args.host
        moved = f" ({args.port} was busy)" if dash.port != args.port else ""
        print(f"teleop dashboard: http://{shown}:{dash.port}{moved} (rig {args.rig!r})", flush=True)
        warn_beyond_loopback("dashboard", args.host, "the page", "anyone who can reach it can steer the robot")
        dash.run()
    finally:
        session.close()
    return 0


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    db = sub.add_parser("dashboard", help="the live web dashboard (Viser)")
    db.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback only)")
    db.add_argument("--port", type=int, default=8080)
    db.add_argument(
        "--allow-origin",
        action="append",
        metavar="URL",
        help="another origin whose pages may open the dashboard, e.g. http://lab-pc:8080 behind a "
        "proxy or tunnel (repeatable; its own loopback and bound address always may)",
    )
    add_zenoh_arguments(db)
    db.set_defaults(func=run)
