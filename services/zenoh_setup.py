"""Zenoh configuration, parsed once for every process (stations, router, CLI, dashboard).

Out of the box everything runs peer to peer on loopback with scouting off: the master listens on
``tcp/127.0.0.1:7447``, the slave on ``tcp/127.0.0.1:7448``, each connects to the other, and the
tools connect to both. ``--connect``, ``--listen`` and ``--zenoh-config FILE.json5`` replace those
defaults for other hosts or routers; ``--mode`` picks peer or client; ``--scout`` turns multicast
discovery on.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import zenoh

from protocol.keys import DEFAULT_RIG, check_rig

DEFAULT_PORTS = {"master": 7447, "slave": 7448, "router": 7446}


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """The Zenoh options every process takes."""
    g = parser.add_argument_group("zenoh")
    g.add_argument("--rig", default=DEFAULT_RIG, type=check_rig, help="rig name (key prefix teleop/<rig>/)")
    g.add_argument("--connect", "-e", metavar="ENDPOINT", action="append",
                   help="endpoint to connect to, e.g. tcp/10.0.0.2:7448 (repeatable)")
    g.add_argument("--listen", "-l", metavar="ENDPOINT", action="append",
                   help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")
    g.add_argument("--zenoh-config", metavar="FILE.json5", help="a Zenoh configuration file")
    g.add_argument("--mode", choices=["peer", "client"], help="Zenoh session mode (default peer)")
    g.add_argument("--scout", action="store_true", help="enable multicast scouting (off by default)")


def default_endpoints(role: str, host: str = "127.0.0.1") -> tuple[list[str], list[str]]:
    """(listen, connect) endpoints of ``role`` on one host: master, slave, router or tool."""
    m, s = f"tcp/{host}:{DEFAULT_PORTS['master']}", f"tcp/{host}:{DEFAULT_PORTS['slave']}"
    if role == "master":
        return [m], [s]
    if role == "slave":
        return [s], [m]
    if role == "router":
        return [f"tcp/{host}:{DEFAULT_PORTS['router']}"], []
    return [], [m, s]


def make_config(args: argparse.Namespace, role: str) -> zenoh.Config:
    """A ``zenoh.Config`` for ``role`` from the parsed options.

    A config file is taken as the base; explicit ``--listen``/``--connect`` replace its endpoints;
    without either, the loopback defaults apply (unless the file sets its own).
    """
    path = getattr(args, "zenoh_config", None)
    conf = zenoh.Config.from_file(path) if path else zenoh.Config()
    listen, connect = default_endpoints(role)
    if role == "router":
        conf.insert_json5("mode", json.dumps("router"))
    elif args.mode:
        conf.insert_json5("mode", json.dumps(args.mode))
    elif not path:
        conf.insert_json5("mode", json.dumps("peer"))
    if args.listen is not None:
        conf.insert_json5("listen/endpoints", json.dumps(args.listen))
    elif not path:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if args.connect is not None:
        conf.insert_json5("connect/endpoints", json.dumps(args.connect))
    elif not path:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if not path or args.scout:
        conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(args.scout)))
    return conf


def open_session(conf: zenoh.Config) -> Any:
    """Open a session; a bad endpoint or config raises :class:`SystemExit` with one readable line."""
    try:
        return zenoh.open(conf)
    except zenoh.ZError as err:
        raise SystemExit(f"teleop: cannot open the Zenoh session: {err}") from None
