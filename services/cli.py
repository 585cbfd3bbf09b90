"""The ``teleop`` command: one entry point, one subcommand per thing a user does.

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
from pathlib import Path
from typing import Any, Sequence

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

        files = write_runs({**{f"free-space_{k}": v for k, v in runs.free.items()}, **runs.contact}, Path(args.out))
        print(f"wrote {len(files)} files to {args.out}", file=sys.stderr)
    if args.json:
        out = experiment.as_json(runs)
        out["wall_s"] = wall_s
        _print_json(out)
    else:
        print("# Paper experiment (simulated rig, reference configuration)\n")
        print(experiment.render_markdown(runs))
        print(f"({len(runs.free) + len(runs.contact)} runs in {wall_s:.1f} s)")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    if args.which == "sim":
        from bench import sim

        return sim.main(quick=args.quick)
    raise ConfigError("bench", f"{args.which!r} is not one of: sim")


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

    b = sub.add_parser("bench", help="benchmarks (print figures, assert nothing)")
    b.add_argument("which", choices=["sim"])
    b.add_argument("--quick", action="store_true", help="shorter runs")
    b.set_defaults(func=cmd_bench)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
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
