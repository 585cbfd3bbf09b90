"""`teleop gains`: show or set controller, observer and impedance gains."""

from __future__ import annotations

import argparse
from typing import Any

from bilateral.controllers import CONTROLLERS
from bilateral.observers import OBSERVERS
from bilateral.params import ConfigError
from services.cli.common import (
    report,
    sides,
    tool_session,
)
from services.zenoh_setup import add_zenoh_arguments


def run(args: argparse.Namespace) -> int:
    from protocol.client import ask
    from protocol.gains import FieldSpec, parse_assignments

    session = tool_session(args)
    try:
        if args.action == "show":
            replies = {s: ask(session, args.rig, s, "gains.show") for s in sides(args.side)}

            def show(d: dict[str, Any]) -> str:
                lines = [f"controller {d['controller']}, observer {d['observer']}"]
                for f in map(FieldSpec.from_wire, d["fields"]):
                    lines.append(
                        f"  {f.group:<18} {f.label():<28} {f.value:<12g} (default {f.default:g}, "
                        f"allowed {'(' if f.lo_open else '['}{f.lo:g}, {f.hi:g}{')' if f.hi_open else ']'})"
                    )
                return "\n".join(lines)

            return report(replies, args.json, show)
        if args.side not in ("master", "slave"):
            raise ConfigError("side", "gains set needs --side master or --side slave")
        try:
            values = parse_assignments(args.values)
        except ValueError as err:
            raise ConfigError("gains", str(err)) from None
        if not values and not (args.controller or args.observer):
            raise ConfigError("gains", "give name=value pairs (e.g. lambda=8) or --controller/--observer")
        replies = {}
        if args.controller or args.observer:
            sel = {k: v for k, v in (("controller", args.controller), ("observer", args.observer)) if v}
            replies[args.side] = ask(session, args.rig, args.side, "select", sel)
        if values and (not replies or replies[args.side].ok):
            replies[args.side] = ask(session, args.rig, args.side, "gains.set", {"values": values})
        return report(
            replies, args.json, lambda d: "applied " + ", ".join(f"{k}={v}" for k, v in d.get("applied", d).items())
        )
    finally:
        session.close()


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    gn = sub.add_parser("gains", help="show or set gains (validated by the station)")
    gn.add_argument("action", choices=["show", "set"])
    gn.add_argument("values", nargs="*", metavar="name=value", help="e.g. lambda=8 rho1=10 afob.delta=12")
    gn.add_argument("--side", choices=["master", "slave", "both"], default=None)
    gn.add_argument("--controller", choices=CONTROLLERS, help="switch controller (set only)")
    gn.add_argument("--observer", choices=OBSERVERS, help="switch observer (set only)")
    gn.add_argument("--json", action="store_true")
    add_zenoh_arguments(gn)
    gn.set_defaults(func=run)
