"""`teleop master` and `teleop slave`: one station, real time over Zenoh."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from bilateral.controllers import CONTROLLERS
from bilateral.observers import OBSERVERS
from bilateral.params import ConfigError
from bilateral.scenarios import SCENARIOS
from services.cli.common import (
    base_config,
    check_rate_hz,
    check_record_path,
    check_runnable,
)
from services.cli.coupling import add_coupling_options, coupling_overrides
from services.units import within_ms
from services.zenoh_setup import add_zenoh_arguments

if TYPE_CHECKING:
    from bilateral.config import SimConfig

#: A networked station starts disarmed and couples on ``teleop arm`` (bilateral/arming.py); a
#: configuration file's ``arming.mode`` and ``--arming`` override it.
STATION_BASE = {"arming": {"mode": "explicit"}}


def _station_config(args: argparse.Namespace, side: str) -> SimConfig:
    # (the configuration's modules, numpy with them, load here: not when `teleop` starts)
    from bilateral.config import SimConfig, apply
    from bilateral.station import WatchdogParams

    cfg = base_config(args, apply(SimConfig(), STATION_BASE))
    over: dict[str, Any] = {}
    if args.arming:
        over["arming"] = {"mode": args.arming}
    sel = {k: v for k, v in (("controller", args.controller), ("observer", args.observer)) if v}
    if sel:
        over[side] = sel
    if args.link_timeout_ms is not None:
        within_ms("link-timeout-ms", args.link_timeout_ms, WatchdogParams, "timeout_margin_s")  # said in ms
        over["watchdog"] = {"timeout_margin_s": args.link_timeout_ms / 1e3}
    over.update(coupling_overrides(args))
    return apply(cfg, over)


def run(args: argparse.Namespace) -> int:
    from bilateral.simulator import simulated_plant
    from services.station import load_plant_factory, run_station
    from services.zenoh_setup import make_config

    check_rate_hz(args.rate_hz)
    if args.spin_us is not None and not 0.0 <= args.spin_us <= 0.5e6 / args.rate_hz:
        half = 0.5e6 / args.rate_hz
        raise ConfigError("spin-us", f"{args.spin_us:g} us is out of range (allowed 0 to {half:g} us: half the period)")
    check_record_path(args.record, args.overwrite)
    cfg = _station_config(args, args.command)
    check_runnable(cfg, 1.0 / args.rate_hz, (args.command,))
    factory = load_plant_factory(args.plant) if args.plant else simulated_plant
    return run_station(
        args.command,
        cfg,
        args.rig,
        args.rate_hz,
        make_config(args, args.command),
        args.scenario,
        args.rt_priority,
        factory,
        args.record or "",
        args.overwrite,
        None if args.spin_us is None else args.spin_us * 1e-6,
    )


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    for side in ("master", "slave"):
        st = sub.add_parser(side, help=f"run the {side} station (real time, Zenoh)")
        st.add_argument(
            "--rate-hz", type=float, default=200.0, help="control rate (default 200 Hz, the paper's 5 ms; up to 1000)"
        )
        st.add_argument("--config", help="TOML file with any parameters")
        st.add_argument(
            "--scenario", default="manual", choices=SCENARIOS, help="scenario to start in (default manual: hold home)"
        )
        st.add_argument(
            "--arming",
            choices=("explicit", "auto"),
            help="explicit (default): start disarmed, couple on `teleop arm` once aligned; "
            "auto: coupled as soon as the peer is seen (as the simulator)",
        )
        st.add_argument("--controller", choices=CONTROLLERS)
        st.add_argument("--observer", choices=OBSERVERS)
        st.add_argument(
            "--link-timeout-ms", type=float, help="watchdog margin beyond the configured delay (default 100)"
        )
        st.add_argument(
            "--plant",
            metavar="NAME|MODULE:FACTORY",
            help="the arm: an installed plant's name (entry-point group teleop.plants, e.g. daq-example) "
            "or a factory (side, config, clock, period_s) -> Plant, e.g. a DAQ driver; "
            "default: the simulated APAM rig",
        )
        st.add_argument(
            "--rt-priority",
            type=int,
            default=0,
            metavar="N",
            help="run the control loop under SCHED_FIFO priority N (1-99; needs root or CAP_SYS_NICE)",
        )
        st.add_argument(
            "--spin-us",
            type=float,
            metavar="US",
            help="busy-wait the last US microseconds before each deadline (0: sleep only, the least CPU, "
            "wake-ups as late as this machine wakes a thread); default: learnt from this machine's "
            "wake-ups, at most 200",
        )
        st.add_argument(
            "--record",
            metavar="FILE.mcap",
            help="record every tick, sample, request and event of this station (MCAP; replay --verify)",
        )
        st.add_argument("--overwrite", action="store_true", help="let --record replace an existing file")
        add_coupling_options(st)
        add_zenoh_arguments(st)
        st.set_defaults(func=run)
