"""`teleop export`: a recording as a dataset (LeRobot v3, Parquet or CSV), force kept at its native rate."""

from __future__ import annotations

import argparse
import sys
from typing import Any


def run(args: argparse.Namespace) -> int:
    from services.export import export
    from services.recording.reader import Malformed

    try:
        written = export(args.file, args.format, args.out, args.fps)
    except ImportError as err:
        print(f"teleop export: needs pyarrow ({err.name}): pip install 'bilateral-teleop[export]'", file=sys.stderr)
        return 2
    except (OSError, ValueError, Malformed) as err:
        print(f"teleop export: {err}", file=sys.stderr)
        return 2
    for p in written:
        print(f"wrote {p}")
    return 0


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    ex = sub.add_parser(
        "export",
        help="a recording as a dataset: LeRobot v3 (frames at --fps, every tick beside them), Parquet or CSV",
    )
    ex.add_argument("file", metavar="FILE.mcap")
    ex.add_argument("--format", choices=("lerobot", "parquet", "csv"), default="lerobot")
    ex.add_argument("--fps", type=float, default=30.0, help="lerobot: frames per second (default 30)")
    ex.add_argument(
        "--out",
        help="lerobot: the dataset directory; parquet/csv: the files' stem (<out>_master.parquet, ...); "
        "default: beside FILE",
    )
    ex.set_defaults(func=run)
