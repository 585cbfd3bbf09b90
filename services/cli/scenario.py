"""`teleop scenario`: start or stop a scenario on both stations."""

from __future__ import annotations

import argparse
from typing import Any

from bilateral.params import ConfigError
from bilateral.scenarios import SCENARIOS
from services.cli.common import (
    report,
    tool_session,
)
from services.zenoh_setup import add_zenoh_arguments


def run(args: argparse.Namespace) -> int:
    from protocol.client import ask

    if args.action == "start" and args.name is None:
        raise ConfigError("scenario", f"start needs a name: one of {', '.join(SCENARIOS)}")
    if args.action == "stop" and args.name is not None:
        raise ConfigError("scenario", f"stop takes no name (got {args.name!r}); it returns both stations to manual")
    session = tool_session(args)
    try:
        if args.action == "start":
            req = {"name": args.name, **({"wall": args.wall} if args.wall else {})}
            replies = {s: ask(session, args.rig, s, "scenario.start", req) for s in ("master", "slave")}
        else:
            replies = {s: ask(session, args.rig, s, "scenario.stop") for s in ("master", "slave")}
        return report(
            replies, args.json, lambda d: f"scenario {d['scenario']}" + (f", wall {d['wall']}" if d.get("wall") else "")
        )
    finally:
        session.close()


#: Every key ``teleop status --json`` promises per station (README); an offline one has them as null.


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    sc = sub.add_parser("scenario", help="start or stop a scenario on both stations")
    sc.add_argument("action", choices=["start", "stop"])
    sc.add_argument("name", nargs="?", choices=list(SCENARIOS), help="start: which scenario (required)")
    sc.add_argument("--wall", choices=["soft", "stiff", "soft-literal", "stiff-literal"])
    sc.add_argument("--json", action="store_true")
    add_zenoh_arguments(sc)
    sc.set_defaults(func=run)
