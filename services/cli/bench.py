"""Benchmarks that print their figures (from a checkout)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from bilateral.params import ConfigError

BENCHMARKS = ("sim", "loop", "link", "dashboard", "multihost", "faults", "couplings", "recording")


def run(args: argparse.Namespace) -> int:
    """Run ``bench/<which>.py`` of the checkout this package runs from (bench/ is not installed)."""
    import importlib

    root = Path(__file__).resolve().parents[2]
    if not (root / "bench" / f"{args.which}.py").is_file():
        raise ConfigError("bench", f"the benchmarks run from a checkout; no bench/{args.which}.py under {root}")
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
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
