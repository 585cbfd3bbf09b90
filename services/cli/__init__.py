"""The ``teleop`` command: one entry point, one subcommand per thing a user does.

    teleop demo        master and slave (and the dashboard) as separate processes on this machine
    teleop master      the master station (operator side), real time over Zenoh
    teleop slave       the slave station (environment side)
    teleop router      a Zenoh router for setups that need one
    teleop dashboard   the live web dashboard
    teleop foxglove    the live rig in Foxglove (WebSocket server; gains, delay, coupling as parameters)
    teleop status      both stations at a glance (or --json)
    teleop scenario    start or stop a scenario on both stations
    teleop arm         couple the arms once aligned (the stations start disarmed)
    teleop disarm      uncouple the arms now
    teleop delay       show or set the emulated network delay, jitter and loss
    teleop coupling    show the coupling, or switch both stations to another one
    teleop gains       show or set controller, observer and impedance gains
    teleop record      record a rig (MCAP, like a bag)
    teleop replay      re-run a recording offline (--verify), or re-publish it (--publish)
    teleop report      a recording as one self-contained HTML page
    teleop export      a recording as a dataset: LeRobot v3, Parquet or CSV (force at its native rate)
    teleop sim         one lock-step simulation, metrics in degrees and N m
    teleop experiment  the paper's comparisons, the delay couplings' map, the master's Z-width
    teleop bench       benchmarks that print their figures

Configuration errors (unknown keys, out-of-range values, bad files) print one line naming the
key, the value and the allowed range, and exit with status 2.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from bilateral.params import ConfigError
from services import version
from services.cli import (
    arming,
    bench,
    coupling,
    dashboard,
    delay,
    demo,
    experiment,
    export,
    foxglove,
    gains,
    record,
    replay,
    report,
    router,
    scenario,
    sim,
    station,
    status,
)

#: The command groups, in the order ``teleop --help`` lists them.
GROUPS = (
    sim,
    experiment,
    station,
    router,
    delay,
    coupling,
    gains,
    record,
    replay,
    report,
    export,
    scenario,
    arming,
    status,
    dashboard,
    foxglove,
    demo,
    bench,
)

#: Options whose value may start with "-" (a negative number with a unit, reported as negative).
VALUE_OPTIONS = ("--m2s", "--s2m", "--jitter", "--loss")


def build_parser() -> argparse.ArgumentParser:
    """The ``teleop`` parser: each group adds its own subcommand(s)."""
    p = argparse.ArgumentParser(
        prog="teleop", description="Bilateral APAM teleoperation: simulate, run stations, watch."
    )
    p.add_argument("--version", action="version", version=f"teleop {version()}")
    p.add_argument(
        "--log-level",
        default="INFO",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="diagnostics on stderr (default INFO); Zenoh's own log follows RUST_LOG",
    )
    sub = p.add_subparsers(dest="command", required=True)
    for group in GROUPS:
        group.add_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``teleop`` command; its exit status."""
    from services.units import fix_negative_values

    parser = build_parser()
    argv = fix_negative_values(list(sys.argv[1:] if argv is None else argv), VALUE_OPTIONS)
    args, extra = parser.parse_known_args(argv)
    # the project's own diagnostics at the chosen level; other libraries' (web servers...) warnings only
    logging.basicConfig(level=logging.WARNING, format="%(message)s", stream=sys.stderr)
    logging.getLogger("teleop").setLevel(args.log_level)
    from services import kernels_env

    kernels_env.apply()  # TELEOP_KERNELS, and where compiled kernels are cached (named only if one compiles)
    if extra:
        # `gains set --side slave lambda=8 rho1=10`: the name=value pairs may follow options
        if getattr(args, "command", None) == "gains" and not any(x.startswith("-") for x in extra):
            args.values = [*args.values, *extra]
        else:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return int(args.func(args))
    except ConfigError as err:
        print(f"teleop: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `teleop experiment paper | head`
        sys.stderr.close()
        return 0
