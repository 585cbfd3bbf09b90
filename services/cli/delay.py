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
    """The ``delay.set`` arguments from ``--m2s 80ms --loss 1%``, checked here in the user's units."""
    from services.units import delay_warnings, parse_duration_ms, parse_percent

    m2s = parse_duration_ms("m2s", args.m2s) if args.m2s is not None else None
    s2m = parse_duration_ms("s2m", args.s2m) if args.s2m is not None else None
    jitter = parse_duration_ms("jitter", args.jitter) if args.jitter is not None else None
    loss = parse_percent("loss", args.loss) if args.loss is not None else None
    req = {k: v for k, v in (("m2s_ms", m2s), ("s2m_ms", s2m), ("jitter_ms", jitter), ("loss", loss)) if v is not None}
    if not req:
        raise ConfigError("delay", "give at least one of --m2s, --s2m, --jitter, --loss")
    for line in delay_warnings(m2s, s2m, jitter, loss):
        print(line, file=sys.stderr)
    return req


#: above this one-way delay `delay set` moves stations still on the direct coupling to DELAY_COUPLING
DELAY_COUPLING_ABOVE_MS = 100.0
DELAY_COUPLING = "mmt"


def _coupling_for_delay(session: Any, rig: str, replies: dict[str, Any]) -> None:
    """Above 100 ms the direct coupling bounces off a stiff wall; mmt holds contact to 2 s (the
    stability map, `teleop experiment delay`). Stations on ``direct`` switch, with a line saying so;
    a coupling the user chose is left alone."""
    from protocol.client import ask, switch_coupling

    shown = [r.data for r in replies.values() if r.ok]
    if not shown or max(max(d["m2s"], d["s2m"]) for d in shown) <= DELAY_COUPLING_ABOVE_MS:
        return
    now = {s: ask(session, rig, s, "coupling.show") for s in ("master", "slave")}
    if not all(r.ok and r.data["coupling"] == "direct" for r in now.values()):
        return
    switched = switch_coupling(session, rig, DELAY_COUPLING)
    if all(r.ok for r in switched.values()):
        print(f"delay above {DELAY_COUPLING_ABOVE_MS:g} ms: both stations switched from the direct coupling to "
              f"{DELAY_COUPLING} (it holds a stiff contact under delay; `teleop experiment delay` has the map). "
              "Go back with `teleop coupling set direct`, or pass --keep-coupling.", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from protocol.client import ask

    req = _delay_request(args) if args.action == "set" else None  # mistakes show before connecting
    session = tool_session(args)
    try:
        if req is None:
            replies = {s: ask(session, args.rig, s, "delay.show") for s in sides(args.side)}
        else:
            replies = {s: ask(session, args.rig, s, "delay.set", req) for s in sides(args.side)}
        code = report(replies, args.json, fmt_delay)
        if req is not None and code == 0 and not args.keep_coupling:
            _coupling_for_delay(session, args.rig, replies)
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
    d.add_argument("--keep-coupling", action="store_true",
                   help=f"above {DELAY_COUPLING_ABOVE_MS:g} ms stay on the direct coupling (default: switch to "
                        f"{DELAY_COUPLING})")
    d.add_argument("--json", action="store_true")
    add_zenoh_arguments(d)
    d.set_defaults(func=run)
