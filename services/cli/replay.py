"""`teleop replay`: re-run a recording's stations offline (--verify), or re-publish it live (--publish)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from services.cli.common import print_json
from services.zenoh_setup import add_zenoh_arguments


def run(args: argparse.Namespace) -> int:
    from services import recording

    if sum(map(bool, (args.verify, args.publish, args.what_if))) != 1:
        print("teleop replay: give one of --verify, --publish or --what-if", file=sys.stderr)
        return 2
    try:
        if args.what_if:
            from services.whatif_report import run as what_if

            text, figures = what_if(args.file, args.what_if, args.report)
            if args.json:
                print_json(figures)
            else:
                print(text)
                print(f"report: {figures['report']}")
            return 0
        if args.verify:
            results = recording.verify_file(args.file)
            if not results:
                print(f"teleop replay: {args.file} holds no station inputs to replay", file=sys.stderr)
                return 1
            if args.json:
                print_json(results)
            for r in results:
                if not args.json:
                    verdict = (
                        "bit for bit"
                        if not r["mismatches"]
                        else (f"{r['mismatches']} MISMATCHES, first at tick {r['first_tick']}")
                    )
                    print(
                        f"{r['side']}: {r['ticks']} ticks replayed, valve commands {verdict}; largest difference "
                        f"{r['max_abs_diff_bar']:.3g} bar"
                    )
            return 0 if all(r["mismatches"] == 0 and r["ticks"] > 0 for r in results) else 1
        from services.replay_publish import publish

        return publish(args)
    except (OSError, ValueError, KeyError, TypeError, RecursionError) as err:  # a hostile file: one line
        print(f"teleop replay: {args.file}: {err}", file=sys.stderr)
        return 1


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    r = sub.add_parser("replay", help="re-run a recording's stations offline (--verify), or re-publish it (--publish)")
    r.add_argument("file", help="a .mcap recording")
    r.add_argument(
        "--verify",
        action="store_true",
        help="replay each station through the station code; exit 1 unless every valve command matches",
    )
    r.add_argument(
        "--what-if",
        nargs="+",
        metavar="NAME=VALUE",
        help="re-run the recorded operator with changes (coupling=mmt delay=500ms jitter=20ms loss=10%% "
        "wall=stiff controller=pid, or any configuration key: slave.gains.fntsmc.lambda=7) and report the "
        "recorded and the counterfactual run side by side",
    )
    r.add_argument("--report", metavar="FILE.md", help="--what-if: where the report goes (default FILE.whatif.md)")
    r.add_argument("--publish", action="store_true", help="re-publish the telemetry on --rig as if live (dashboard)")
    r.add_argument("--speed", type=float, default=1.0, help="--publish: playback speed (default 1)")
    r.add_argument(
        "--wait",
        type=float,
        default=10.0,
        metavar="S",
        help="--publish: wait up to S seconds for a viewer (a dashboard) before playing (default 10)",
    )
    r.add_argument("--json", action="store_true")
    add_zenoh_arguments(r)
    r.set_defaults(func=run)
