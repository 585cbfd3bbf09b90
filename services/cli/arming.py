"""`teleop arm` and `teleop disarm`: couple the two arms once aligned, or uncouple them now."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from services.cli.common import print_json, report, tool_session
from services.units import duration_in
from services.zenoh_setup import add_zenoh_arguments


def run_arm(args: argparse.Namespace) -> int:
    from protocol.client import arm

    wait_s = args.wait
    session = tool_session(args)
    try:
        ok, line = arm(session, args.rig, wait_s)
    finally:
        session.close()
    if args.json:
        print_json({"armed": ok, "text": line})
    else:
        print(line, file=sys.stdout if ok else sys.stderr)
    return 0 if ok else 1


def run_disarm(args: argparse.Namespace) -> int:
    from protocol.client import ask

    session = tool_session(args)
    try:
        replies = {
            side: ask(session, args.rig, side, "disarm", {"why": "teleop disarm"}) for side in ("master", "slave")
        }
        return report(replies, args.json, lambda d: f"{d['arming']} ({d['arming_why']})")
    finally:
        session.close()


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    a = sub.add_parser(
        "arm",
        help="couple the arms: the slave glides onto the master's angle, then both arm (the operator feels force)",
    )
    a.add_argument(
        "--wait",
        type=duration_in("s"),
        default=30.0,
        metavar="DURATION",
        help="how long to wait for both to arm (default 30s)",
    )
    a.add_argument("--json", action="store_true")
    add_zenoh_arguments(a)
    a.set_defaults(func=run_arm)
    d = sub.add_parser("disarm", help="uncouple the arms now: the slave holds, the operator is shown no force")
    d.add_argument("--json", action="store_true")
    add_zenoh_arguments(d)
    d.set_defaults(func=run_disarm)
