"""`teleop record`: record one rig's traffic from the network into rotating MCAP files."""

from __future__ import annotations

import argparse
from typing import Any

from services.units import duration_in
from services.zenoh_setup import add_zenoh_arguments


def run(args: argparse.Namespace) -> int:
    from services.bag import run as record

    return record(args)


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    r = sub.add_parser("record", help="record a rig's telemetry, samples, requests and events (MCAP, like a bag)")
    r.add_argument("--out", required=True, metavar="DIR", help="folder for the files (<rig>_<time>.mcap)")
    r.add_argument(
        "--split-mb", type=float, metavar="N", help="start a new file past N MB (default 100; 0: never split)"
    )
    r.add_argument(
        "--duration", type=duration_in("s"), metavar="S", help="stop after S seconds (or 90s; default: until Ctrl-C)"
    )
    add_zenoh_arguments(r)
    r.set_defaults(func=run)
