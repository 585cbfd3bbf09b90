"""The compiled lock-step loop against the plain-Python objects, in the runs studies are made of
(``teleop bench sweep``). "compiled" is what a study's worker runs: the whole loop of both stations,
doors, delay lines and rigs compiled (:mod:`bilateral.lockstep`); "plain" the objects stepped tick by
tick in plain Python (what runs without numba, or with ``TELEOP_KERNELS=python``).

Prints, asserts nothing, each figure beside its baseline in the same run:

* each literal wall's contact run at 1 s (27 s hold; the cells that were 68 % of the delay map's
  time): seconds per run plain and compiled, the ratio, and the largest difference between the
  two runs' records (0: bit for bit);
* a Monte-Carlo study (contact-stiff at 1 s, +-10 % on the slave's inertia, muscle force, spring
  and damping coefficients and regulator lags) through ``teleop experiment sweep``'s local
  backend on every core: 100 runs plain, 1000 compiled (the issue's study), runs per second and
  the first 100 rows compared.

``--quick``: 3 s holds and a 12-run study both ways.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from bilateral import kernels, sweep
from bilateral.config import SimConfig, apply
from bilateral.simulator import SimResult, simulate


def _run(cfg: SimConfig, compiled: bool) -> tuple[SimResult, float]:
    with kernels.preferred(compiled):
        t0 = time.perf_counter()
        r = simulate(cfg)
        return r, time.perf_counter() - t0


def _max_diff(a: SimResult, b: SimResult) -> float:
    d = 0.0
    for side in ("master", "slave"):
        for k, x in getattr(a, side).items():
            y = getattr(b, side)[k]
            both = np.isfinite(x) & np.isfinite(y)
            if not np.array_equal(np.isnan(x), np.isnan(y)):
                return float("inf")
            if both.any():
                d = max(d, float(np.max(np.abs(x[both] - y[both]))))
    return d


def _same_rows(a: list[dict[str, object]], b: list[dict[str, object]]) -> bool:
    def eq(x: object, y: object) -> bool:
        return x == y or (isinstance(x, float) and isinstance(y, float) and x != x and y != y)

    if len(a) != len(b):
        return False
    return all(x.keys() == y.keys() and all(eq(x[k], y[k]) for k in x) for x, y in zip(a, b, strict=True))


def study(runs: int, hold_s: float) -> sweep.Study:
    vary = {
        f"slave_rig.{k}": {"pm": 0.10}
        for k in ("inertia_factor", "muscle_f_factor", "muscle_k_factor", "muscle_b_factor", "t_fill_s", "t_exhaust_s")
    }
    base = apply(
        SimConfig(),
        {
            "scenario": "contact-stiff",
            "scenarios": {"hold_s": hold_s},
            "link": {"m2s_delay_s": 1.0, "s2m_delay_s": 1.0},
        },
    )
    return sweep.study(vary, base, "bench", seed=1, draws=runs)


def main(quick: bool = False) -> int:
    if not kernels.available():
        print("numba is not installed (or TELEOP_KERNELS=python): nothing compiled to compare with")
        return 0
    hold = 3.0 if quick else 27.0
    t0 = time.perf_counter()
    kernels.rig_advance(True)(0, (1.0,) * kernels.N_CONST, np.zeros((1, 8)), 0.0, 0.0, 3.0, 3.0, 0.0, 0.0, 0.005)
    print(f"compiled kernel ready in {time.perf_counter() - t0:.2f} s (numba import and its cache; once a process)\n")
    print(f"## One contact run at 1 s, {hold:g} s hold, one core\n")
    print("| wall | coupling | plain [s] | compiled [s] | plain / compiled | max record difference |")
    print("|---|---|---:|---:|---:|---:|")
    for wall in ("soft-literal", "stiff-literal", "stiff"):
        for coupling in ("direct", "mmt"):
            cfg = apply(
                SimConfig(),
                {
                    "scenario": f"contact-{wall}",
                    "scenarios": {"hold_s": hold},
                    "coupling": {"kind": coupling},
                    "link": {"m2s_delay_s": 1.0, "s2m_delay_s": 1.0},
                },
            )
            a, ta = _run(cfg, False)
            b, tb = _run(cfg, True)
            print(f"| {wall} | {coupling} | {ta:.2f} | {tb:.2f} | {ta / tb:.2f} | {_max_diff(a, b):.3g} |")

    from services import sweep as runner

    n_plain = 12 if quick else 100  # the baseline: plain Python at ~1.6 runs/s would take 10 min for 1000
    n = 12 if quick else 1000
    jobs = len(os.sched_getaffinity(0))
    print(f"\n## A Monte-Carlo (contact-stiff at 1 s, +-10 % slave plant), {jobs} processes\n")
    print("| path | runs | wall [s] | runs/s | rows |")
    print("|---|---:|---:|---:|---|")
    rows = {}
    for mode, runs in (("python", n_plain), ("compiled", n)):
        old = os.environ.get(kernels.ENV)
        os.environ[kernels.ENV] = mode  # the workers inherit it
        try:
            with tempfile.TemporaryDirectory() as d:
                res = runner.run(study(runs, hold), Path(d) / "s", "local", jobs)
        finally:
            if old is None:
                os.environ.pop(kernels.ENV, None)
            else:
                os.environ[kernels.ENV] = old
        rows[mode] = res["rows"]
        same = ""
        if mode != "python":  # run i is the study's seed and i alone: the first runs are the plain ones
            first = rows[mode][:n_plain]
            same = f"the first {n_plain} " + ("equal to plain" if _same_rows(rows["python"], first) else "DIFFER")
        print(f"| {mode} | {runs} | {res['wall_s']:.1f} | {runs / res['wall_s']:.2f} | {same} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
