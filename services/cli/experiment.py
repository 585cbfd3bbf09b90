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
    jsonable,
    print_json,
)


def recorded_cell(args: tuple[Any, Any, str]) -> dict[str, Any]:
    """One cell of the map in a worker process; with an output folder, its MCAP recording too."""
    from bilateral import delaymap
    from bilateral.simulator import simulate

    c, base, out_dir = args
    if not out_dir:
        return delaymap.cell((c, base))
    from services.report import write_recording

    r = simulate(c.config(base), keep_log=True)
    name = f"{c.coupling}_{c.scenario}_{c.delay_ms:g}ms" + (f"_loss{c.loss * 100:g}" if c.loss else "")
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    write_recording(r, Path(out_dir) / f"{name}.mcap")
    return delaymap.row(c, r.metrics)


def map_corner(args: argparse.Namespace) -> tuple[tuple[str, ...], tuple[str, ...], tuple[float, ...]]:
    """``--couplings``, ``--walls``, ``--delays``: the part of the map to run (all by default)."""
    from bilateral import delaymap
    from bilateral.coupling import COUPLINGS
    from services.units import parse_duration_ms

    def listed(flag: str, given: str | None, allowed: tuple[str, ...]) -> tuple[str, ...]:
        if not given:
            return allowed
        names = tuple(dict.fromkeys(n.strip() for n in given.split(",") if n.strip()))
        wrong = [n for n in names if n not in allowed]
        if wrong or not names:
            raise ConfigError(flag, f"{', '.join(wrong) or repr(given)}: not one of {', '.join(allowed)}")
        return names

    couplings = listed("couplings", args.couplings, COUPLINGS)
    walls = listed("walls", args.walls, delaymap.WALLS)
    if "direct" not in couplings:
        couplings = ("direct", *couplings)  # every ratio is to direct's
    delays: tuple[float, ...] = delaymap.DELAYS_MS
    if args.delays:
        delays = tuple(sorted({parse_duration_ms("delays", d) for d in args.delays.split(",") if d.strip()}))
        if 0.0 not in delays:
            delays = (0.0, *delays)  # the slave's force is compared with direct's at 0 ms
    return couplings, walls, delays


#: The most worker processes (or a Ray study's chunks) ``--jobs`` may ask for.
MAX_JOBS = 1024


def run_delay(args: argparse.Namespace) -> int:
    """The stability map: every cell on its own process (both cores), progress per finished cell."""
    import json

    from services.sweep import StudyPool

    rows: dict[int, dict[str, Any]] = {}
    with StudyPool(args.jobs) as pool:  # the workers start while the map is built
        from bilateral import delaymap

        base = base_config(args)
        todo = delaymap.cells(args.quick, *map_corner(args))
        jobs = pool.jobs
        prog = Progress(not args.quiet)
        t0 = time.perf_counter()
        out_dir = str(Path(args.out)) if args.out else ""
        # the literal walls' runs take several times longer (the rig sub-steps the stiff contact):
        # started first, they do not leave one core idle at the end
        order = sorted(range(len(todo)), key=lambda i: "literal" not in todo[i].scenario)
        cells = [(c, base, out_dir) for c in todo]
        for n, (i, row) in enumerate(pool.run(recorded_cell, cells, order)):
            rows[i] = row
            prog(todo[i].label, n, len(todo), 1.0)
        wall_s = time.perf_counter() - t0
    ordered = [rows[i] for i in range(len(todo))]
    delaymap.relate(ordered)
    for r in ordered:
        if r["scenario"].startswith("contact-"):
            r["goals"] = delaymap.goals(r)
    best = [
        {"scenario": k[0], "delay_ms": k[1], "loss": k[2], "coupling": b["coupling"] if b else None}
        for k, b in delaymap.best(ordered).items()
    ]
    summary = {
        "runs": ordered,
        "best": best,
        "best_rule": delaymap.BEST_RULE,
        "wall_s": wall_s,
        "runs_per_s": len(todo) / wall_s,
        "jobs": jobs,
        "quick": args.quick,
        "hold_s": todo[0].hold_s,
    }
    if args.out:
        from services.report import write_delay_map

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "delay_map.json").write_text(json.dumps(jsonable(summary), indent=1), encoding="utf-8")
        png = write_delay_map(ordered, out / "delay_map.png")
        print(f"wrote delay_map.json{' and delay_map.png' if png else ''} to {out}", file=sys.stderr)
    if args.json:
        print_json(summary)
    else:
        print(f"# Delay map: verdict and transparency ({todo[0].hold_s:g} s hold; rules: docs/design.md)\n")
        print(delaymap.render_markdown(ordered))
        print(f"\n({len(todo)} runs in {wall_s:.1f} s on {jobs} processes: {len(todo) / wall_s:.2f} runs/s)")
    return 0


def run_zwidth(args: argparse.Namespace) -> int:
    """The master's Z-width: every (K, B) wall on its own process, the stable region and the map."""
    import json

    from services.sweep import StudyPool

    rows: dict[int, dict[str, Any]] = {}
    with StudyPool(args.jobs) as pool:  # the workers start while the walls are listed
        from bilateral import zwidth

        base = base_config(args)
        hold = zwidth.QUICK_HOLD_S if args.quick else zwidth.HOLD_S
        todo = [(k, b, base, hold) for b in zwidth.DAMPING_NMS_RAD for k in zwidth.STIFFNESS_NM_RAD]
        jobs = pool.jobs
        prog = Progress(not args.quiet)
        t0 = time.perf_counter()
        for n, (i, row) in enumerate(pool.run(zwidth.cell, todo)):
            rows[i] = row
            prog(f"K {todo[i][0]:g} N m/rad, B {todo[i][1]:g} N m s/rad", n, len(todo), 1.0)
        wall_s = time.perf_counter() - t0
    ordered = [rows[i] for i in range(len(todo))]
    summary = {"walls": ordered, **zwidth.summary(ordered), "hold_s": hold, "wall_s": wall_s, "jobs": jobs}
    if args.out:
        from services.report import write_zwidth

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "zwidth.json").write_text(json.dumps(jsonable(summary), indent=1), encoding="utf-8")
        png = write_zwidth(ordered, out / "zwidth.png")
        print(f"wrote zwidth.json{' and zwidth.png' if png else ''} to {out}", file=sys.stderr)
    if args.json:
        print_json(summary)
    else:
        print(f"# Z-width of the master station ({hold:g} s hold; the verdict's rule on the rendered wall)\n")
        print(zwidth.render_markdown(ordered))
        print(f"\n({len(todo)} walls in {wall_s:.1f} s on {jobs} processes)")
    return 0


def _literal(text: str) -> Any:
    """A value typed on the command line: a TOML literal (number, true/false, quoted string), else the text."""
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def vary_flags(given: list[str]) -> dict[str, Any]:
    """``--vary`` flags to a study's ``vary`` table: ``KEY=pm:0.1``, ``KEY=uniform:LO:HI``,
    ``KEY=normal:MEAN:SD``, ``KEY=choice:A:B`` (random); ``KEY=A,B,C`` (a grid axis); ``KEY=V``.

    Raises:
        ConfigError: A flag without ``=``.
    """
    from bilateral.sweep import DISTRIBUTIONS

    out: dict[str, Any] = {}
    for flag in given:
        key, eq, spec = flag.partition("=")
        if not eq or not key.strip():
            raise ConfigError("vary", f"{flag!r}: KEY=SPEC (e.g. slave_rig.inertia_factor=pm:0.1)")
        head, colon, rest = spec.partition(":")
        if colon and head in DISTRIBUTIONS:
            vals = [_literal(x) for x in rest.split(":")]
            out[key.strip()] = {head: vals[0] if head == "pm" and len(vals) == 1 else vals}
        elif "," in spec:
            out[key.strip()] = [_literal(x.strip()) for x in spec.split(",") if x.strip()]
        else:
            out[key.strip()] = _literal(spec)
    return out


def run_sweep(args: argparse.Namespace) -> int:
    """A Monte-Carlo or grid study: Parquet rows, a summary with confidence intervals, resumable."""
    from bilateral import sweep
    from services import sweep as runner

    try:
        import pyarrow  # noqa: F401
    except ImportError:
        print(
            "teleop experiment sweep writes its rows as Parquet: pip install 'bilateral-teleop[sweep]' (pyarrow)",
            file=sys.stderr,
        )
        return 2
    base = base_config(args)
    if args.study:
        if args.vary:
            raise ConfigError("vary", "give the study file or --vary flags, not both")
        path = Path(args.study)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as e:
            raise ConfigError("study", f"cannot read {path}: {e.strerror or e}") from None
        s = sweep.parse_study(text, str(path), base)
    elif args.vary:
        s = sweep.study(vary_flags(args.vary), base, args.name or "study", args.seed, args.draws)
    else:
        raise ConfigError("study", "give a study file (--study FILE) or what to vary (--vary KEY=SPEC)")
    out = Path(args.out) if args.out else Path("out") / "sweep" / s.name
    prog = Progress(not args.quiet)
    print(
        f"study {s.name!r}: {s.runs} runs ({len(s.points)} grid points x {s.draws} draws), seed {s.seed}, "
        f"backend {args.backend}, results in {out}",
        file=sys.stderr,
    )
    try:
        res = runner.run(s, out, args.backend, args.jobs or 0, args.address, prog)
    except (runner.StudyMismatch, RuntimeError) as e:  # another study in the folder; ray missing
        print(f"teleop experiment sweep: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        from services.sweep import done_runs

        n = len(done_runs(out)) if (out / "parts").exists() else 0
        print(f"\ninterrupted: {n} of {s.runs} runs are in {out}; the same command resumes", file=sys.stderr)
        return 130
    if res["resumed"]:
        print(f"resumed: {res['resumed']} runs were done already, {res['ran']} run now", file=sys.stderr)
    if args.json:
        print_json({k: v for k, v in res.items() if k != "rows"} | {"out": str(out)})
    else:
        print(f"# Study {s.name} ({s.runs} runs, seed {s.seed}; rows in {out / 'runs.parquet'})\n")
        print(sweep.render_markdown(s, res["summary"]))
        rate = res["ran"] / res["wall_s"] if res["wall_s"] > 0 else 0.0
        print(f"\n({res['ran']} runs in {res['wall_s']:.1f} s: {rate:.2f} runs/s)")
    return 0


def run(args: argparse.Namespace) -> int:
    from bilateral import experiment

    if args.jobs is not None and not 0 <= args.jobs <= MAX_JOBS:
        raise ConfigError("jobs", f"{args.jobs} is out of range (allowed 0 to {MAX_JOBS}; 0: one per core)")
    if args.which == "sweep":
        return run_sweep(args)
    if args.which == "delay":
        return run_delay(args)
    if args.which == "zwidth":
        return run_zwidth(args)
    if args.which != "paper":
        raise ConfigError("experiment", f"{args.which!r} is not one of: paper, delay, zwidth, sweep")
    from bilateral import kernels

    base = base_config(args)
    t0 = time.perf_counter()
    # eight 25-30 s runs: the compiled loop pays for its load (~1 s) here, as in a study's worker
    # (the same records to the bit; plain Python without numba or with TELEOP_KERNELS=python)
    compiled = kernels.available()
    with kernels.preferred(compiled):
        runs = experiment.run_paper(base, progress=Progress(not args.quiet), keep_log=bool(args.out))
    wall_s = time.perf_counter() - t0
    if args.out:
        from services.report import write_runs

        files = write_runs(
            {
                **{f"free-space_{k}": v for k, v in runs.free.items()},
                **{f"free-space-received-velocity_{k}": v for k, v in runs.free_received.items()},
                **runs.contact,
            },
            Path(args.out),
        )
        print(f"wrote {len(files)} files to {args.out}", file=sys.stderr)
    if args.json:
        out = experiment.as_json(runs)
        out["wall_s"] = wall_s
        out["kernels"] = "compiled" if compiled else "python"
        print_json(out)
    else:
        print("# Paper experiment (simulated rig, reference configuration)\n")
        print(experiment.render_markdown(runs))
        how = "the compiled loop" if compiled else "as objects, plain Python"
        print(f"({len(runs.free) + len(runs.free_received) + len(runs.contact)} runs in {wall_s:.1f} s, {how})")
    return 0


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    e = sub.add_parser(
        "experiment",
        help="the paper's comparisons (paper), the delay couplings' map of verdict and "
        "transparency (delay), the master's Z-width (zwidth), or a Monte-Carlo/grid study (sweep)",
    )
    e.add_argument("which", choices=["paper", "delay", "zwidth", "sweep"])
    e.add_argument(
        "--quick", action="store_true", help="delay, zwidth: 3 s holds instead of 27 s / 8 s (a faster, weaker map)"
    )
    e.add_argument("--jobs", type=int, help="delay, zwidth, sweep: processes (default, or 0: the cores available)")
    e.add_argument(
        "--couplings", metavar="C,C", help="delay: only these couplings (direct always runs: the ratios are to it)"
    )
    e.add_argument("--walls", metavar="W,W", help="delay: only these walls (soft, stiff, soft-literal, stiff-literal)")
    e.add_argument(
        "--delays",
        metavar="MS,MS",
        help="delay: only these one-way delays, each with its unit: 0,1000ms,2s (0 always runs)",
    )
    e.add_argument("--config", help="TOML file over the reference configuration")
    e.add_argument("--study", metavar="FILE", help="sweep: the study (TOML: name, seed, draws, [base], [vary])")
    e.add_argument(
        "--vary",
        action="append",
        metavar="KEY=SPEC",
        help="sweep, without --study: a configuration key to vary: pm:0.1 (+-10 %%), uniform:LO:HI, "
        "normal:MEAN:SD, choice:A:B (random); A,B,C (a grid axis); V (a constant). Repeatable",
    )
    e.add_argument("--draws", type=int, default=1, help="sweep, without --study: random draws per grid point")
    e.add_argument("--seed", type=int, default=0, help="sweep, without --study: the study's seed")
    e.add_argument("--name", help="sweep, without --study: the study's name (its folder under out/sweep)")
    e.add_argument(
        "--backend",
        choices=["local", "ray"],
        default="local",
        help="sweep: local (this machine's cores) or ray (a Ray cluster: --address, or a local head)",
    )
    e.add_argument("--address", help="sweep --backend ray: the cluster (ray://HOST:10001 or HOST:6379)")
    e.add_argument(
        "--out",
        help="paper: each run's CSV, PNG and MCAP recording; delay: the map's JSON and PNG "
        "and each run's MCAP recording; zwidth: its JSON and PNG; sweep: its folder (default "
        "out/sweep/NAME; started again on it, a study runs only what is missing)",
    )
    e.add_argument("--json", action="store_true")
    e.add_argument("--quiet", action="store_true")
    e.set_defaults(func=run)
