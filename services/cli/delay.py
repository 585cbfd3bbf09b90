"""`teleop delay`: show or set the emulated network delay, jitter and loss."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from bilateral.params import ConfigError
from services.cli.common import (
    fmt_delay,
    report,
    sides,
    tool_session,
)
from services.zenoh_setup import add_zenoh_arguments


def _delay_request(args: argparse.Namespace) -> dict[str, Any]:
    """The ``delay.set`` arguments (seconds, loss a fraction) from ``--m2s 80ms --loss 1%``, checked
    here in the user's units."""
    from services.units import delay_warnings, parse_duration_ms, parse_percent

    m2s = parse_duration_ms("m2s", args.m2s) if args.m2s is not None else None
    s2m = parse_duration_ms("s2m", args.s2m) if args.s2m is not None else None
    jitter = parse_duration_ms("jitter", args.jitter) if args.jitter is not None else None
    loss = parse_percent("loss", args.loss) if args.loss is not None else None
    req = {k: v / 1e3 for k, v in (("m2s_s", m2s), ("s2m_s", s2m), ("jitter_s", jitter)) if v is not None}
    if loss is not None:
        req["loss"] = loss
    if not req:
        raise ConfigError("delay", "give at least one of --m2s, --s2m, --jitter, --loss")
    for line in delay_warnings(m2s, s2m, jitter, loss):
        print(line, file=sys.stderr)
    return req


def run(args: argparse.Namespace) -> int:
    from protocol.client import ask, set_delay

    req = _delay_request(args) if args.action == "set" else None  # mistakes show before connecting
    session = tool_session(args)
    try:
        if req is None:
            replies = {s: ask(session, args.rig, s, "delay.show") for s in sides(args.side)}
            return report(replies, args.json, fmt_delay)
        notes: list[str] = []
        replies = set_delay(session, args.rig, req, tuple(sides(args.side)), args.keep_coupling, notes)
        code = report(replies, args.json, fmt_delay)
        for line in notes:
            print(line, file=sys.stderr)
        return code
    finally:
        session.close()


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    d = sub.add_parser("delay", help="show or set the emulated network delay")
    d.add_argument("action", choices=["show", "set"])
    d.add_argument("--m2s", metavar="DURATION", help="master -> slave one-way delay, with its unit: 80ms or 0.08s")
    d.add_argument("--s2m", metavar="DURATION", help="slave -> master one-way delay, with its unit: 80ms or 0.08s")
    d.add_argument("--jitter", metavar="DURATION", help="uniform +- jitter, both directions: 5ms")
    d.add_argument("--loss", metavar="PERCENT", help="sample loss, both directions, as a percentage: 1%%")
    d.add_argument("--side", choices=["master", "slave", "both"], default="both")
    d.add_argument(
        "--keep-coupling", action="store_true", help="above 100 ms stay on the direct coupling (default: switch to mmt)"
    )
    d.add_argument("--json", action="store_true")
    add_zenoh_arguments(d)
    d.set_defaults(func=run)
