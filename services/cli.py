"""The ``teleop`` command: one entry point, one subcommand per thing a user does.

    teleop demo        master and slave (and the dashboard) as separate processes on this machine
    teleop master      the master station (operator side), real time over Zenoh
    teleop slave       the slave station (environment side)
    teleop router      a Zenoh router for setups that need one
    teleop dashboard   the live web dashboard
    teleop delay       show or set the emulated network delay, jitter and loss
    teleop gains       show or set controller, observer and impedance gains
    teleop scenario    start or stop a scenario on both stations
    teleop status      both stations at a glance (or --json)
    teleop sim         one lock-step simulation, metrics in degrees and N m
    teleop experiment  the paper's comparisons beside its published values
    teleop bench       benchmarks that print their figures

Configuration errors (unknown keys, out-of-range values, bad files) print one line naming the
key, the value and the allowed range, and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bilateral.config import SimConfig, apply, parse_toml
from bilateral.controllers import CONTROLLERS
from bilateral.observers import OBSERVERS
from bilateral.params import ConfigError
from bilateral.scenarios import SCENARIOS


def _jsonable(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def _print_json(obj: Any) -> None:
    print(json.dumps(_jsonable(obj), indent=2, ensure_ascii=False))


class Progress:
    """Progress on stderr: a rewritten line on a terminal, a few plain lines otherwise."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self._last = ""

    def __call__(self, label: str, i: int, n: int, frac: float) -> None:
        if not self.enabled:
            return
        if self.tty:
            sys.stderr.write(f"\r[{i + 1}/{n}] {label:<24} {frac * 100:5.1f}%")
            if frac >= 1.0 and i + 1 == n:
                sys.stderr.write("\n")
            sys.stderr.flush()
        elif frac >= 1.0 and label != self._last:
            self._last = label
            print(f"[{i + 1}/{n}] {label} done", file=sys.stderr, flush=True)


def load_config_file(path: str | None) -> SimConfig:
    """The reference configuration, overridden by a TOML file if one is given."""
    if not path:
        return SimConfig()
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(path, f"cannot read the configuration file: {err.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(path, "the configuration file is not UTF-8 text") from None
    return parse_toml(text, path)


def _base_config(args: argparse.Namespace) -> SimConfig:
    return load_config_file(getattr(args, "config", None))


def cmd_sim(args: argparse.Namespace) -> int:
    from bilateral.observers import observer_warning
    from bilateral.simulator import simulate, summary

    cfg = _base_config(args)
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
    if args.delay_ms is not None:
        over["link"] = {"m2s_delay_s": args.delay_ms / 1e3, "s2m_delay_s": args.delay_ms / 1e3}
    if args.seed is not None:
        over["seed"] = args.seed
    if args.wall:
        over["wall"] = args.wall
    cfg = apply(cfg, over)
    cfg.run_length_s()  # fail early on an endless scenario without --duration
    for name, chosen in (("master", cfg.master), ("slave", cfg.slave)):
        warning = observer_warning(chosen.controller, chosen.observer)
        if warning:
            print(f"teleop sim: {name}: {warning}", file=sys.stderr)
    prog = Progress(not args.quiet)
    t0 = time.perf_counter()
    result = simulate(cfg, progress=lambda f: prog(cfg.scenario, 0, 1, f))
    wall_s = time.perf_counter() - t0
    out = summary(result, wall_s)
    if args.out:
        from services.report import write_runs

        write_runs({f"{cfg.scenario}_{cfg.master.controller}": result}, Path(args.out))
    if args.json:
        _print_json(out)
        return 0
    m = result.metrics
    print(f"scenario {cfg.scenario}, controller {out['controller']}, observer {out['observer']}, "
          f"delay m2s {cfg.link.m2s_delay_s * 1e3:g} ms / s2m {cfg.link.s2m_delay_s * 1e3:g} ms")
    print(f"simulated {out['duration_s']:.2f} s in {wall_s:.2f} s ({out['realtime_factor']:.0f}x real time)")
    print()
    print("| tracking error | L2[e] (deg) | e_max (deg) |")
    print("|---|---:|---:|")
    for key, label in (("ms", "θm − θs"), ("ds", "θd − θs"), ("dm", "θd − θm")):
        print(f"| {label} | {m[f'l2_{key}_deg']:.4f} | {m[f'emax_{key}_deg']:.4f} |")
    print()
    print("| observer | RMSE slave (N m) | RMSE master (N m) |")
    print("|---|---:|---:|")
    for n, o in m["observers"].items():  # type: ignore[union-attr]
        sel = " (selected)" if n == cfg.master.observer else ""
        print(f"| {n.upper()}{sel} | {o['rmse_slave_nm']:.4f} | {o['rmse_master_nm']:.4f} |")
    print()
    print(f"transparency error τ̂md + τ̂sd: RMS {m['transparency_rms_nm']:.4f} N m")
    print(f"contact episodes: {m['contact_episodes']}"
          + (" (" + ", ".join(f"{a:.2f}–{b:.2f} s" for a, b in m["contact_intervals_s"]) + ")"  # type: ignore[union-attr]
             if m["contact_episodes"] else ""))
    print(f"largest |ΔP| commanded: {m['max_abs_delta_p_bar']:.3f} bar")
    return 0


def cmd_experiment(args: argparse.Namespace) -> int:
    from bilateral import experiment

    if args.which != "paper":
        raise ConfigError("experiment", f"{args.which!r} is not one of: paper")
    base = _base_config(args)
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
        _print_json(out)
    else:
        print("# Paper experiment (simulated rig, reference configuration)\n")
        print(experiment.render_markdown(runs))
        print(f"({len(runs.free) + len(runs.free_received) + len(runs.contact)} runs in {wall_s:.1f} s)")
    return 0


BENCHMARKS = ("sim", "loop", "link", "dashboard", "multihost")


def cmd_bench(args: argparse.Namespace) -> int:
    """Run ``bench/<which>.py`` of the checkout this package runs from (bench/ is not installed)."""
    import importlib

    root = Path(__file__).resolve().parents[1]
    if not (root / "bench" / f"{args.which}.py").is_file():
        raise ConfigError("bench", f"the benchmarks run from a checkout; no bench/{args.which}.py under {root}")
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    module = importlib.import_module(f"bench.{args.which}")
    return int(module.main(quick=args.quick))


def _station_config(args: argparse.Namespace, side: str) -> SimConfig:
    cfg = _base_config(args)
    over: dict[str, Any] = {}
    sel = {k: v for k, v in (("controller", args.controller), ("observer", args.observer)) if v}
    if sel:
        over[side] = sel
    if args.link_timeout_ms is not None:
        over["watchdog"] = {"timeout_margin_s": args.link_timeout_ms / 1e3}
    return apply(cfg, over)


def cmd_station(args: argparse.Namespace) -> int:
    from bilateral.simulator import simulated_plant
    from services.station import load_plant_factory, run_station
    from services.zenoh_setup import make_config

    if not 1.0 <= args.rate_hz <= 1000.0:
        raise ConfigError("rate_hz", f"{args.rate_hz!r} is out of range (allowed [1, 1000])")
    cfg = _station_config(args, args.command)
    factory = load_plant_factory(args.plant) if args.plant else simulated_plant
    return run_station(args.command, cfg, args.rig, args.rate_hz, make_config(args, args.command), args.scenario,
                       args.rt_priority, factory)


def cmd_router(args: argparse.Namespace) -> int:
    import signal
    import threading

    from services.zenoh_setup import make_config, open_session

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    session = open_session(make_config(args, "router"))
    try:
        print(f"teleop router: {session.zid()} listening on {args.listen or ['tcp/127.0.0.1:7446']}",
              file=sys.stderr, flush=True)
        stop.wait()
    finally:
        session.close()
    return 0


def _tool_session(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from services.zenoh_setup import make_config, open_session

    return open_session(make_config(args, "tool"))


def _sides(arg: str | None) -> list[str]:
    return ["master", "slave"] if arg in (None, "both") else [arg]


def _report(replies: dict[str, Any], as_json: bool, show: Any) -> int:
    ok = all(r.ok for r in replies.values())
    if as_json:
        _print_json({side: ({"ok": True, **r.data} if r.ok else {"ok": False, "error": r.error})
                     for side, r in replies.items()})
    else:
        for side, r in replies.items():
            if r.ok:
                print(f"{side}: {show(r.data)}")
                if r.data.get("warning"):
                    print(f"{side}: {r.data['warning']}", file=sys.stderr)
            else:
                print(f"{side}: error: {r.error}", file=sys.stderr)
    return 0 if ok else 1


def _fmt_delay(d: dict[str, Any]) -> str:
    return (f"m2s {d['m2s']:g} ms, s2m {d['s2m']:g} ms, jitter {d['jitter']:g} ms, loss {d['loss'] * 100:g} %")


def _delay_request(args: argparse.Namespace) -> dict[str, Any]:
    """The ``delay.set`` arguments from ``--m2s 80ms --loss 1%``, checked here in the user's units."""
    from services.units import delay_warnings, parse_duration_ms, parse_percent

    m2s = parse_duration_ms("m2s", args.m2s) if args.m2s is not None else None
    s2m = parse_duration_ms("s2m", args.s2m) if args.s2m is not None else None
    jitter = parse_duration_ms("jitter", args.jitter) if args.jitter is not None else None
    loss = parse_percent("loss", args.loss) if args.loss is not None else None
    req = {k: v for k, v in (("m2s_ms", m2s), ("s2m_ms", s2m), ("jitter_ms", jitter), ("loss", loss)) if v is not None}
    if not req:
        raise ConfigError("delay", "give at least one of --m2s, --s2m, --jitter, --loss")
    for line in delay_warnings(m2s, s2m, jitter, loss):
        print(line, file=sys.stderr)
    return req


def cmd_delay(args: argparse.Namespace) -> int:
    from protocol.client import ask

    req = _delay_request(args) if args.action == "set" else None  # mistakes show before connecting
    session = _tool_session(args)
    try:
        if req is None:
            replies = {s: ask(session, args.rig, s, "delay.show") for s in _sides(args.side)}
        else:
            replies = {s: ask(session, args.rig, s, "delay.set", req) for s in _sides(args.side)}
        return _report(replies, args.json, _fmt_delay)
    finally:
        session.close()


def cmd_gains(args: argparse.Namespace) -> int:
    from protocol.client import ask
    from protocol.gains import FieldSpec, parse_assignments

    session = _tool_session(args)
    try:
        if args.action == "show":
            replies = {s: ask(session, args.rig, s, "gains.show") for s in _sides(args.side)}

            def show(d: dict[str, Any]) -> str:
                lines = [f"controller {d['controller']}, observer {d['observer']}"]
                for f in map(FieldSpec.from_wire, d["fields"]):
                    lines.append(f"  {f.group:<18} {f.label():<28} {f.value:<12g} (default {f.default:g}, "
                                 f"allowed {'(' if f.lo_open else '['}{f.lo:g}, {f.hi:g}{')' if f.hi_open else ']'})")
                return "\n".join(lines)
            return _report(replies, args.json, show)
        if args.side not in ("master", "slave"):
            raise ConfigError("side", "gains set needs --side master or --side slave")
        try:
            values = parse_assignments(args.values)
        except ValueError as err:
            raise ConfigError("gains", str(err)) from None
        if not values and not (args.controller or args.observer):
            raise ConfigError("gains", "give name=value pairs (e.g. lambda=8) or --controller/--observer")
        replies = {}
        if args.controller or args.observer:
            sel = {k: v for k, v in (("controller", args.controller), ("observer", args.observer)) if v}
            replies[args.side] = ask(session, args.rig, args.side, "select", sel)
        if values and (not replies or replies[args.side].ok):
            replies[args.side] = ask(session, args.rig, args.side, "gains.set", {"values": values})
        return _report(replies, args.json, lambda d: "applied " + ", ".join(f"{k}={v}" for k, v in d.get("applied", d).items()))
    finally:
        session.close()


def cmd_scenario(args: argparse.Namespace) -> int:
    from protocol.client import ask

    if args.action == "start" and args.name is None:
        raise ConfigError("scenario", f"start needs a name: one of {', '.join(SCENARIOS)}")
    if args.action == "stop" and args.name is not None:
        raise ConfigError("scenario", f"stop takes no name (got {args.name!r}); it returns both stations to manual")
    session = _tool_session(args)
    try:
        if args.action == "start":
            req = {"name": args.name, **({"wall": args.wall} if args.wall else {})}
            replies = {s: ask(session, args.rig, s, "scenario.start", req) for s in ("master", "slave")}
        else:
            replies = {s: ask(session, args.rig, s, "scenario.stop") for s in ("master", "slave")}
        return _report(replies, args.json, lambda d: f"scenario {d['scenario']}" + (f", wall {d['wall']}" if d.get("wall") else ""))
    finally:
        session.close()


#: Every key ``teleop status --json`` promises per station (README); an offline one has them as null.
STATUS_KEYS = (
    "online", "rate_hz", "rate_target_hz", "deadline_misses", "ticks", "period_error_p50_ms",
    "period_error_p99_ms", "period_error_max_ms", "compute_p50_ms", "compute_max_ms", "rtt_ms", "link",
    "link_state", "link_trips", "delay_ms", "tracking_error_deg", "pair_error_deg", "theta_deg", "tau_hat_nm",
    "estimates_nm", "scenario", "scenario_time_s", "scenario_remaining_s", "wall", "controller", "observer",
    "samples_received", "sample_drops", "samples_lost_emulated", "requests_ok", "request_drops",
)


def status_snapshot(session: Any, rig: str, timeout_s: float = 1.5) -> dict[str, dict[str, Any]]:
    """Both stations' status, ``online`` from liveliness (see README for the fields)."""
    from protocol.client import ask, online

    alive = online(session, rig)
    out: dict[str, dict[str, Any]] = {}
    for side in ("master", "slave"):
        if side in alive:
            r = ask(session, rig, side, "status", timeout_s=timeout_s)
            if r.ok:
                out[side] = {**r.data, "online": True}
                continue
            out[side] = {"online": True, "error": r.error}
        else:
            out[side] = {"online": False}
        for k in STATUS_KEYS:
            out[side].setdefault(k, None)
        out[side]["link"] = out[side]["link"] or "lost"
    return out


def cmd_status(args: argparse.Namespace) -> int:
    session = _tool_session(args)
    try:
        while True:
            snap = status_snapshot(session, args.rig)
            if args.json:
                _print_json(snap)
            else:
                for side, st in snap.items():
                    if not st["online"]:
                        print(f"{side:<6}  OFFLINE")
                        continue
                    if "error" in st:
                        print(f"{side:<6}  online, but: {st['error']}")
                        continue
                    rtt = st["rtt_ms"]
                    print(f"{side:<6}  online  {st['rate_hz']:7.1f} Hz  misses {st['deadline_misses']:<5} "
                          f"rtt {'-' if rtt is None else f'{rtt:.1f} ms':<9} link {st['link']:<5} "
                          f"delay {_fmt_delay(st['delay_ms'])}")
                    left = st.get("scenario_remaining_s")
                    print(f"        scenario {st['scenario']} ({st['scenario_time_s']:.1f} s"
                          + (f", {max(left, 0.0):.1f} s left" if left is not None else "")
                          + f"), link trips {st.get('link_trips', 0)}, {st['controller']}+"
                          f"{st['observer']}, θ {st['theta_deg']:+.2f} deg, tracking error "
                          f"{st['tracking_error_deg']:+.3f} deg, τ̂ {st['tau_hat_nm']:+.3f} N m, "
                          f"drops {sum(st['sample_drops'].values())}")
            if not args.watch:
                return 0
            time.sleep(1.0)
            print()
    except KeyboardInterrupt:
        return 0
    finally:
        session.close()


def cmd_dashboard(args: argparse.Namespace) -> int:
    import signal

    from services.zenoh_setup import make_config, open_session
    from web_ui.dashboard import Dashboard

    session = open_session(make_config(args, "tool"))
    try:
        dash = Dashboard(session, args.rig, host=args.host, port=args.port)
        signal.signal(signal.SIGTERM, lambda *_: dash.stop_event.set())
        signal.signal(signal.SIGINT, lambda *_: dash.stop_event.set())
        shown = "127.0.0.1" if args.host in ("127.0.0.1", "localhost") else args.host
        print(f"teleop dashboard: http://{shown}:{args.port} (rig {args.rig!r})", flush=True)
        if args.host not in ("127.0.0.1", "localhost", "::1"):
            print("teleop dashboard: warning: bound beyond loopback and the page has no authentication; "
                  "anyone who can reach it can steer the robot", file=sys.stderr, flush=True)
        dash.run()
    finally:
        session.close()
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from services.demo import run_demo

    return run_demo(args)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="teleop", description="Bilateral APAM teleoperation: simulate, run stations, watch.")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("sim", help="run one lock-step simulation and print its metrics")
    s.add_argument("--scenario", choices=SCENARIOS)
    s.add_argument("--controller", choices=CONTROLLERS, help="both sides (default fntsmc)")
    s.add_argument("--observer", choices=OBSERVERS, help="the one fed to the controllers (all three run)")
    s.add_argument("--delay-ms", type=float, help="one-way delay each direction [ms]")
    s.add_argument("--duration", type=float, help="run length [s] (default: the scenario's)")
    s.add_argument("--wall", help="wall preset: soft, stiff, soft-literal, stiff-literal")
    s.add_argument("--seed", type=int)
    s.add_argument("--config", help="TOML file with any parameters")
    s.add_argument("--out", help="write the time series (CSV) and a plot (PNG) to this folder")
    s.add_argument("--json", action="store_true", help="print one JSON object (see README)")
    s.add_argument("--quiet", action="store_true", help="no progress on stderr")
    s.set_defaults(func=cmd_sim)

    e = sub.add_parser("experiment", help="the paper's comparisons beside its published values")
    e.add_argument("which", choices=["paper"])
    e.add_argument("--config", help="TOML file over the reference configuration")
    e.add_argument("--out", help="write each run's time series (CSV) and plots (PNG) here")
    e.add_argument("--json", action="store_true")
    e.add_argument("--quiet", action="store_true")
    e.set_defaults(func=cmd_experiment)

    from services.zenoh_setup import add_zenoh_arguments

    for side in ("master", "slave"):
        st = sub.add_parser(side, help=f"run the {side} station (real time, Zenoh)")
        st.add_argument("--rate-hz", type=float, default=200.0, help="control rate (default 200 Hz, the paper's 5 ms; up to 1000)")
        st.add_argument("--config", help="TOML file with any parameters")
        st.add_argument("--scenario", default="manual", choices=SCENARIOS, help="scenario to start in (default manual: hold home)")
        st.add_argument("--controller", choices=CONTROLLERS)
        st.add_argument("--observer", choices=OBSERVERS)
        st.add_argument("--link-timeout-ms", type=float, help="watchdog margin beyond the configured delay (default 100)")
        st.add_argument("--plant", metavar="MODULE:FACTORY",
                        help="the arm: a factory (side, config, clock, period_s) -> Plant, e.g. a DAQ driver; "
                             "default: the simulated APAM rig")
        st.add_argument("--rt-priority", type=int, default=0, metavar="N",
                        help="run the control loop under SCHED_FIFO priority N (1-99; needs root or CAP_SYS_NICE)")
        add_zenoh_arguments(st)
        st.set_defaults(func=cmd_station)

    r = sub.add_parser("router", help="run a Zenoh router")
    add_zenoh_arguments(r)
    r.set_defaults(func=cmd_router)

    d = sub.add_parser("delay", help="show or set the emulated network delay")
    d.add_argument("action", choices=["show", "set"])
    d.add_argument("--m2s", metavar="DURATION", help="master -> slave one-way delay, with its unit: 80ms or 0.08s")
    d.add_argument("--s2m", metavar="DURATION", help="slave -> master one-way delay, with its unit: 80ms or 0.08s")
    d.add_argument("--jitter", metavar="DURATION", help="uniform +- jitter, both directions: 5ms")
    d.add_argument("--loss", metavar="PERCENT", help="sample loss, both directions, as a percentage: 1%%")
    d.add_argument("--side", choices=["master", "slave", "both"], default="both")
    d.add_argument("--json", action="store_true")
    add_zenoh_arguments(d)
    d.set_defaults(func=cmd_delay)

    gn = sub.add_parser("gains", help="show or set gains (validated by the station)")
    gn.add_argument("action", choices=["show", "set"])
    gn.add_argument("values", nargs="*", metavar="name=value", help="e.g. lambda=8 rho1=10 afob.delta=12")
    gn.add_argument("--side", choices=["master", "slave", "both"], default=None)
    gn.add_argument("--controller", choices=CONTROLLERS, help="switch controller (set only)")
    gn.add_argument("--observer", choices=OBSERVERS, help="switch observer (set only)")
    gn.add_argument("--json", action="store_true")
    add_zenoh_arguments(gn)
    gn.set_defaults(func=cmd_gains)

    sc = sub.add_parser("scenario", help="start or stop a scenario on both stations")
    sc.add_argument("action", choices=["start", "stop"])
    sc.add_argument("name", nargs="?", choices=list(SCENARIOS), help="start: which scenario (required)")
    sc.add_argument("--wall", choices=["soft", "stiff", "soft-literal", "stiff-literal"])
    sc.add_argument("--json", action="store_true")
    add_zenoh_arguments(sc)
    sc.set_defaults(func=cmd_scenario)

    stt = sub.add_parser("status", help="both stations at a glance")
    stt.add_argument("--json", action="store_true", help="one JSON object with master and slave (see README)")
    stt.add_argument("--watch", action="store_true", help="repeat every second")
    add_zenoh_arguments(stt)
    stt.set_defaults(func=cmd_status)

    db = sub.add_parser("dashboard", help="the live web dashboard (Viser)")
    db.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback only)")
    db.add_argument("--port", type=int, default=8080)
    add_zenoh_arguments(db)
    db.set_defaults(func=cmd_dashboard)

    dm = sub.add_parser("demo", help="master and slave (and the dashboard) on this machine")
    dm.add_argument("--rate-hz", type=float, default=200.0)
    dm.add_argument("--scenario", default="tour", choices=["tour", *SCENARIOS],
                    help="what to show (default tour: free space, soft wall, stiff wall, looping)")
    dm.add_argument("--no-dashboard", action="store_true", help="do not start the dashboard")
    dm.add_argument("--port", type=int, default=8080, help="dashboard port (default 8080)")
    dm.add_argument("--master-port", type=int, default=7447, help="the master station's Zenoh port (default 7447)")
    dm.add_argument("--slave-port", type=int, default=7448, help="the slave station's Zenoh port (default 7448)")
    dm.add_argument("--duration", type=float, help="stop by itself after this many seconds")
    dm.add_argument("--rig", default="default")
    dm.set_defaults(func=cmd_demo)

    b = sub.add_parser("bench", help="benchmarks (print figures, assert nothing)")
    b.add_argument("which", choices=BENCHMARKS)
    b.add_argument("--quick", action="store_true", help="shorter runs")
    b.set_defaults(func=cmd_bench)
    return p


#: Options whose value may start with "-" (a negative number with a unit, reported as negative).
VALUE_OPTIONS = ("--m2s", "--s2m", "--jitter", "--loss")


def main(argv: Sequence[str] | None = None) -> int:
    from services.units import fix_negative_values

    parser = build_parser()
    argv = fix_negative_values(list(sys.argv[1:] if argv is None else argv), VALUE_OPTIONS)
    args, extra = parser.parse_known_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
