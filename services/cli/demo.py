"""`teleop demo`: master, slave and dashboard as separate processes here."""

from __future__ import annotations

import argparse
from typing import Any

from bilateral.scenarios import SCENARIOS
from services.units import duration_in


def run(args: argparse.Namespace) -> int:
    from bilateral.params import ConfigError
    from services.cli.common import check_rate_hz
    from services.demo import run_demo

    if args.duration is not None and not args.duration > 0:
        raise ConfigError("duration", f"{args.duration:g} s: the demo's duration is more than 0 s (or leave it out)")
    check_rate_hz(args.rate_hz)
    return run_demo(args)


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    dm = sub.add_parser("demo", help="master and slave (and the dashboard) on this machine")
    dm.add_argument("--rate-hz", type=float, default=200.0)
    dm.add_argument(
        "--scenario",
        default="tour",
        choices=["tour", *SCENARIOS],
        help="what to show (default tour: free space, soft wall, stiff wall, looping)",
    )
    dm.add_argument("--no-dashboard", action="store_true", help="do not start the dashboard")
    dm.add_argument("--port", type=int, default=8080, help="dashboard port (default 8080)")
    dm.add_argument(
        "--foxglove", action="store_true", help="also serve the rig to Foxglove (teleop foxglove, loopback)"
    )
    dm.add_argument("--foxglove-port", type=int, default=8765, help="the Foxglove server's port (default 8765)")
    dm.add_argument("--master-port", type=int, default=7447, help="the master station's Zenoh port (default 7447)")
    dm.add_argument("--slave-port", type=int, default=7448, help="the slave station's Zenoh port (default 7448)")
    dm.add_argument(
        "--duration", type=duration_in("s"), metavar="S", help="stop by itself after S seconds (or 90s, 2000ms)"
    )
    dm.add_argument("--rig", default="default")
    dm.set_defaults(func=run)
