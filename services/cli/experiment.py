"""The paper's comparisons beside its published values."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from bilateral.params import ConfigError
from services.cli.common import (
    Progress,
    base_config,
    print_json,
)


def run(args: argparse.Namespace) -> int:
    from bilateral import experiment

    if args.which != "paper":
        raise ConfigError("experiment", f"{args.which!r} is not one of: paper")
    base = base_config(args)
    t0 = time.perf_counter()
    runs = experiment.run_paper(base, progress=Progress(not args.quiet))
    wall_s = time.perf_counter() - t0
    if args.out:
        from services.report import write_runs

        files = write_runs({**{f"free-space_{k}": v for k, v in runs.free.items()},
                            **{f"free-space-received-velocity_{k}": v for k, v in runs.free_received.items()},
                            **runs.contact}, Path(args.out))
        print(f"wrote {len(files)} files to {args.out}", file=sys.stderr)
    if args.json:
        out = experiment.as_json(runs)
        out["wall_s"] = wall_s
        print_json(out)
    else:
        print("# Paper experiment (simulated rig, reference configuration)\n")
        print(experiment.render_markdown(runs))
        print(f"({len(runs.free) + len(runs.free_received) + len(runs.contact)} runs in {wall_s:.1f} s)")
    return 0


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    e = sub.add_parser("experiment", help="the paper's comparisons beside its published values")
    e.add_argument("which", choices=["paper"])
    e.add_argument("--config", help="TOML file over the reference configuration")
    e.add_argument("--out", help="write each run's time series (CSV) and plots (PNG) here")
    e.add_argument("--json", action="store_true")
    e.add_argument("--quiet", action="store_true")
    e.set_defaults(func=run)
