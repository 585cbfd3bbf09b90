"""Benchmarks that print their figures (from a checkout)."""

from __future__ import annotations

import argparse
from typing import Any

from bilateral.params import ConfigError

BENCHMARKS = ("sim", "sweep", "loop", "scale", "link", "dashboard", "multihost", "faults", "couplings", "recording")


def run(args: argparse.Namespace) -> int:
    """Run the benchmark ``bench.<which>`` (installed with the package)."""
    import importlib

    module = importlib.import_module(f"bench.{args.which}")
    if args.hostile:
        if args.which != "faults":
            raise ConfigError("hostile", "only `teleop bench faults --hostile` has attacks to run")
        return int(module.main(quick=args.quick, hostile_only=True))
    return int(module.main(quick=args.quick))


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    b = sub.add_parser("bench", help="benchmarks (print figures, assert nothing)")
    b.add_argument("which", choices=BENCHMARKS)
    b.add_argument("--quick", action="store_true", help="shorter runs")
    b.add_argument(
        "--hostile",
        action="store_true",
        help="faults: the adversarial run's attacks instead (forged samples, replays, a fake master)",
    )
    b.set_defaults(func=run)
