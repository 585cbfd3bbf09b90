"""One lock-step simulation, metrics in degrees and N m."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bilateral.controllers import CONTROLLERS
from bilateral.observers import OBSERVERS
from bilateral.scenarios import SCENARIOS
from services.cli.common import (
    Progress,
    base_config,
    check_record_path,
    check_runnable,
    print_json,
)
from services.cli.coupling import add_coupling_options, coupling_overrides
from services.units import duration_in

if TYPE_CHECKING:
    from bilateral.config import SimConfig


def run(args: argparse.Namespace) -> int:
    from bilateral.config import apply
    from bilateral.observers import observer_warning
    from bilateral.simulator import Simulation, summary
    from services.units import check_ms, delay_warnings, parse_duration_ms, parse_percent

    cfg = base_config(args)
    over: dict[str, Any] = {}
    if args.scenario:
        over["scenario"] = args.scenario
    side: dict[str, Any] = {}
    if args.controller:
        side["controller"] = args.controller
    if args.observer:
        side["observer"] = args.observer
    if side:
        over["master"] = side
        over["slave"] = side
    if args.duration is not None:
        over["duration_s"] = args.duration
    link: dict[str, Any] = {}
    if args.delay_ms is not None:
        delay_ms = check_ms("delay-ms", args.delay_ms)
        link.update(m2s_delay_s=delay_ms / 1e3, s2m_delay_s=delay_ms / 1e3)
    if args.jitter is not None:
        link["jitter_s"] = parse_duration_ms("jitter", args.jitter) / 1e3
    if args.loss is not None:
        link["loss"] = parse_percent("loss", args.loss)
    if link:
        over["link"] = link
    if args.hold_s is not None:
        over["scenarios"] = {"hold_s": args.hold_s}
    over.update(coupling_overrides(args))
    if args.seed is not None:
        over["seed"] = args.seed
    if args.wall:
        over["wall"] = args.wall
    cfg = apply(cfg, over)
    if link:  # the network as configured (a config file's too), where the user set part of it here
        ln = cfg.link
        for line in delay_warnings(ln.m2s_delay_s * 1e3, ln.s2m_delay_s * 1e3, ln.jitter_s * 1e3, ln.loss):
            print(f"teleop sim: {line}", file=sys.stderr)
    cfg.run_length_s()  # fail early on an endless scenario without --duration
    check_record_path(args.record, args.overwrite)
    check_runnable(cfg, cfg.dt_s)
    for name, chosen in (("master", cfg.master), ("slave", cfg.slave)):
        warning = observer_warning(chosen.controller, chosen.observer)
        if warning:
            print(f"teleop sim: {name}: {warning}", file=sys.stderr)
    prog = Progress(not args.quiet)
    t0 = time.perf_counter()
    sim = Simulation(cfg, keep_log=bool(args.record))
    try:
        result = sim.run(progress=lambda f: prog(cfg.scenario, 0, 1, f))
    finally:
        sim.close()
    wall_s = time.perf_counter() - t0
    relate_to_direct(result.metrics, cfg, args.quiet)
    if args.record:
        from bilateral.params import as_dict
        from services.recording import write_simulation

        path = write_simulation(
            args.record,
            as_dict(cfg),
            cfg.dt_s,
            {s: sim.records[s].rows for s in sim.records},
            sim.logs,
            overwrite=args.overwrite,
        )
        print(f"recorded {path} ({path.stat().st_size / 1e6:.1f} MB)", file=sys.stderr)
    out = summary(result, wall_s)
    if args.out:
        from services.report import write_runs

        write_runs({f"{cfg.scenario}_{cfg.master.controller}": result}, Path(args.out))
    if args.json:
        print_json(out)
        return 0
    m = result.metrics
    print(
        f"scenario {cfg.scenario}, controller {out['controller']}, observer {out['observer']}, "
        f"coupling {cfg.coupling.kind}, delay m2s {cfg.link.m2s_delay_s * 1e3:g} ms / s2m "
        f"{cfg.link.s2m_delay_s * 1e3:g} ms, jitter {cfg.link.jitter_s * 1e3:g} ms, loss {cfg.link.loss * 100:g} %"
    )
    print(f"simulated {out['duration_s']:.2f} s in {wall_s:.2f} s ({out['realtime_factor']:.0f}x real time)")
    print()
    print("| tracking error | L2[e] (deg) | e_max (deg) |")
    print("|---|---:|---:|")
    for key, label in (("ms", "θm − θs"), ("ds", "θd − θs"), ("dm", "θd − θm")):
        print(f"| {label} | {m[f'l2_{key}_deg']:.4f} | {m[f'emax_{key}_deg']:.4f} |")
    print()
    print("| observer | RMSE slave (N m) | RMSE master (N m) |")
    print("|---|---:|---:|")
    for n, o in m["observers"].items():
        sel = " (selected)" if n == cfg.master.observer else ""
        print(f"| {n.upper()}{sel} | {o['rmse_slave_nm']:.4f} | {o['rmse_master_nm']:.4f} |")
    print()
    print(f"transparency error τ̂md + τ̂sd: RMS {m['transparency_rms_nm']:.4f} N m")
    print(
        f"contact episodes: {m['contact_episodes']}"
        + (
            " (" + ", ".join(f"{a:.2f}–{b:.2f} s" for a, b in m["contact_intervals_s"]) + ")"
            if m["contact_episodes"]
            else ""
        )
    )
    print(f"largest |ΔP| commanded: {m['max_abs_delta_p_bar']:.3f} bar")
    print(
        f"coupling {cfg.coupling.kind}: channel energy generated {m['channel_energy_generated_j']:.4f} J, "
        f"PC dissipated {m['pc_dissipated_j']:.4f} J"
    )
    if "verdict" in m:
        pp, mg = m["hold_pp_nm"], m["verdict_margins"]
        print(
            f"verdict: {m['verdict']} (hold peak-to-peak {pp[0]:.3f} -> {pp[1]:.3f} N m, ratio "
            f"{mg.get('pp_ratio', math.nan):.2f} of 0.8, {mg.get('pp_over_bound', math.nan):.2f} of its bound; "
            f"|dP| at its limit {mg.get('dp_at_limit_pct', 0.0):.0f} % of the hold (10 divergent); "
            f"{mg['episodes']} contact episode(s), {len(mg['separations'])} separation(s); drift 2 s after release "
            f"{m['drift_after_release_deg']:.3f} deg)"
        )
    tr = m.get("transparency") or {}
    if "steady_force_error_pct" in tr:
        ratio = tr.get("slave_force_ratio")
        print(
            f"what the operator feels: shown {tr['shown_force_nm']:.3f} N m against the true "
            f"{tr['true_force_nm']:.3f} (error {tr['steady_force_error_pct']:.1f} %), peak ratio "
            f"{tr['peak_ratio']:.2f}, largest one-tick change {tr['force_step_max_nm']:.3f} N m, felt stiffness "
            f"{tr['k_felt_nm_rad']:.0f} against {tr['k_true_nm_rad']:.0f} N m/rad, master "
            f"{tr['master_offset_deg']:.3f} deg past the slave, onset {tr['onset_s']:.2f} s"
            + (f", slave's force {ratio:.2f}x direct's at 0 ms" if isinstance(ratio, float) else "")
        )
    elif "effort_rms_nm" in tr:
        print(
            f"free space with the hand on the master: force shown {tr['shown_rms_nm']:.3f} N m RMS, the "
            f"operator's effort {tr['effort_rms_nm']:.3f} N m RMS, the master {tr['hand_lag_deg']:.3f} deg RMS "
            f"behind the hand"
        )
    return 0


def relate_to_direct(metrics: dict[str, Any], cfg: SimConfig, quiet: bool) -> None:
    """A contact run's slave force against ``direct`` at 0 ms with the same hand and wall
    (``metrics.transparency.slave_force_ratio``): that run too, unless this is it."""
    from bilateral.config import apply
    from bilateral.simulator import simulate
    from bilateral.transparency import REFERENCE_OVERRIDES, relate

    tr = metrics.get("transparency")
    if not tr or not cfg.scenario.startswith("contact-"):
        return
    ref_cfg = apply(cfg, REFERENCE_OVERRIDES)
    if not quiet and ref_cfg != cfg:
        print("teleop sim: and direct at 0 ms with the same hand, for the slave's force ratio", file=sys.stderr)
    ref = metrics if ref_cfg == cfg else simulate(ref_cfg).metrics
    relate(tr, ref.get("transparency") or {})


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    s = sub.add_parser("sim", help="run one lock-step simulation and print its metrics")
    s.add_argument("--scenario", choices=SCENARIOS)
    s.add_argument("--controller", choices=CONTROLLERS, help="both sides (default fntsmc)")
    s.add_argument("--observer", choices=OBSERVERS, help="the one fed to the controllers (all three run)")
    s.add_argument(
        "--delay-ms", type=duration_in("ms"), metavar="MS", help="one-way delay each direction [ms; or 0.1s]"
    )
    s.add_argument(
        "--jitter",
        metavar="DURATION",
        help="uniform +- jitter on each delay, with its unit: 20ms "
        "(seeded by --seed: the same run twice gives the same result)",
    )
    s.add_argument("--loss", metavar="PERCENT", help="sample loss each direction: 10%% (seeded)")
    s.add_argument(
        "--hold-s",
        type=duration_in("s"),
        metavar="S",
        help="contact: the operator keeps pushing S seconds before the ramp-down (the run lengthens)",
    )
    s.add_argument(
        "--duration", type=duration_in("s"), metavar="S", help="run length [s; or 500ms] (default: the scenario's)"
    )
    s.add_argument("--wall", help="wall preset: soft, stiff, soft-literal, stiff-literal")
    s.add_argument("--seed", type=int)
    add_coupling_options(s)
    s.add_argument("--config", help="TOML file with any parameters")
    s.add_argument("--out", help="write the time series (CSV) and a plot (PNG) to this folder")
    s.add_argument(
        "--record",
        metavar="FILE.mcap",
        help="record the run (MCAP, JSON channels; teleop replay --verify, teleop report)",
    )
    s.add_argument("--overwrite", action="store_true", help="let --record replace an existing file")
    s.add_argument("--json", action="store_true", help="print one JSON object (see README)")
    s.add_argument("--quiet", action="store_true", help="no progress on stderr")
    s.set_defaults(func=run)
