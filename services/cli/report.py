"""`teleop report`: a recording as one self-contained HTML page."""

from __future__ import annotations

import argparse
import sys
from typing import Any


def run(args: argparse.Namespace) -> int:
    try:
        import matplotlib  # noqa: F401  (the figures)
    except ImportError:
        print(
            "teleop report: the figures need matplotlib: pip install 'bilateral-teleop[plots]' "
            "(or pip install -e '.[plots]' in a checkout)",
            file=sys.stderr,
        )
        return 1
    from services.report_html import write

    try:
        out = write(args.file, args.out)
    except (OSError, ValueError, KeyError, TypeError, RecursionError) as err:  # a hostile file: one line
        print(f"teleop report: {args.file}: {err}", file=sys.stderr)
        return 1
    print(f"wrote {out}")
    return 0


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    r = sub.add_parser("report", help="a recording as one self-contained HTML page (figures, metrics, timeline)")
    r.add_argument("file", help="a .mcap recording")
    r.add_argument("--out", metavar="report.html", help="where to write it (default: beside the recording)")
    r.set_defaults(func=run)
