"""Running a study (:mod:`bilateral.sweep`): backends, Parquet parts, resume, summary.

The output folder holds ``study.json`` (the study and its identity), ``parts/`` (one Parquet file
per finished chunk of runs, each written to a temporary name and renamed, so an interrupted study
leaves only whole parts), and at the end ``runs.parquet`` (every row, by run), ``summary.json``,
``summary.md`` and ``verdicts.png``. Started again on the same folder with the same study, only the
runs no part holds are run; with another study it refuses and says so.

Backends: ``local`` spreads chunks over this machine's cores (spawned processes); ``ray`` sends
the same chunks to a Ray cluster (``ray.init(address)``; no address: a local head of its own) and
ships the ``bilateral`` package with them. Both call :func:`bilateral.sweep.run_rows`, so they
give the same rows for the same study.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from bilateral import sweep
from bilateral.sweep import Study


def _indexed(job: tuple[Callable[[Any], Any], int, Any]) -> tuple[int, Any]:
    fn, i, arg = job
    return i, fn(arg)


class StudyPool:
    """A study's worker processes on this machine (spawned, :func:`services.kernels_env.study_worker`):
    the sweep's local backend, the delay map's and the Z-width's. They start at once, so they import
    and load while the caller builds its work; :meth:`run` hands them that work. On leaving, the
    workers are killed rather than waited for through their interpreters' teardown (numba and scipy
    loaded: 0.2-0.3 s); a study writes what they return, so a killed worker loses nothing written.

    Args:
        jobs: Worker processes (None or 0: the cores this process may use).
    """

    def __init__(self, jobs: int | None = None) -> None:
        import multiprocessing as mp

        from services import kernels_env

        self.jobs = jobs or max(1, len(os.sched_getaffinity(0)))
        self._pool = mp.get_context("spawn").Pool(self.jobs, initializer=kernels_env.study_worker)

    def run(
        self, fn: Callable[[Any], Any], args: Sequence[Any], order: Sequence[int] | None = None
    ) -> Iterator[tuple[int, Any]]:
        """``(i, fn(args[i]))`` as each finishes, handed out in ``order`` (default: as listed); a
        run's error is raised here."""
        jobs = [(fn, i, args[i]) for i in (range(len(args)) if order is None else order)]
        yield from self._pool.imap_unordered(_indexed, jobs)

    def __enter__(self) -> StudyPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self._pool.terminate()
        self._pool.join()


class StudyMismatch(Exception):
    """The output folder holds another study's results."""


def _parts(out: Path) -> list[Path]:
    return sorted((out / "parts").glob("part-*.parquet"))


def done_runs(out: Path) -> set[int]:
    """The runs the folder's parts already hold."""
    import pyarrow.parquet as pq

    done: set[int] = set()
    for p in _parts(out):
        done.update(int(x) for x in pq.read_table(p, columns=["run"]).column("run").to_pylist())
    return done


def prepare(s: Study, out: Path) -> set[int]:
    """Make (or check) the output folder for ``s``; the runs already done there.

    Raises:
        StudyMismatch: The folder holds another study.
    """
    out.mkdir(parents=True, exist_ok=True)
    meta = out / "study.json"
    ident = s.identity()
    if meta.exists():
        try:
            old = json.loads(meta.read_text(encoding="utf-8")).get("identity")
        except (OSError, ValueError):
            old = None
        if old != ident:
            raise StudyMismatch(
                f"{out} holds the results of another study ({old or 'unreadable study.json'}, this one is {ident}); "
                "give another --out, or delete the folder to start again"
            )
        return done_runs(out)
    tmp = meta.with_suffix(".tmp")
    tmp.write_text(json.dumps({"identity": ident, **s.describe()}, indent=1, default=str), encoding="utf-8")
    os.replace(tmp, meta)
    return set()


def _columns(rows: list[dict[str, Any]]) -> list[str]:
    cols: dict[str, None] = {}
    for r in rows:
        cols.update(dict.fromkeys(r))
    return list(cols)


def _table(rows: list[dict[str, Any]]) -> Any:
    import pyarrow as pa

    cols = _columns(rows)
    return pa.table({c: [r.get(c) for r in rows] for c in cols})


def write_part(out: Path, rows: list[dict[str, Any]]) -> Path:
    """One chunk's rows as a Parquet part, written whole or not at all."""
    import pyarrow.parquet as pq

    runs = [r["run"] for r in rows]
    d = out / "parts"
    d.mkdir(exist_ok=True)
    path = d / f"part-{min(runs):07d}-{max(runs):07d}.parquet"
    tmp = path.with_suffix(".tmp")
    try:
        pq.write_table(_table(rows), tmp)
        os.replace(tmp, path)
    except BaseException:  # interrupted mid-write (Ctrl-C): no half part is left
        tmp.unlink(missing_ok=True)
        raise
    return path


def read_rows(out: Path) -> list[dict[str, Any]]:
    """Every row the parts hold, by run (a run in two parts, after a crash between them, once)."""
    import pyarrow.parquet as pq

    rows: dict[int, dict[str, Any]] = {}
    for p in _parts(out):
        for r in pq.read_table(p).to_pylist():
            rows.setdefault(int(r["run"]), r)
    return [rows[i] for i in sorted(rows)]


def chunks(todo: list[int], workers: int) -> list[list[int]]:
    """The runs in chunks: about four per worker (so the last ones finish together), at most 25
    runs each (an interrupted study loses at most a chunk per worker)."""
    if not todo:
        return []
    size = max(1, min(25, -(-len(todo) // (4 * max(1, workers)))))
    return [todo[i : i + size] for i in range(0, len(todo), size)]


def _local(s: Study, work: list[list[int]], jobs: int) -> Iterator[list[dict[str, Any]]]:
    import functools

    with StudyPool(jobs) as pool:
        for _, rows in pool.run(functools.partial(sweep.run_rows, s), work):
            yield rows


def _ray(s: Study, work: list[list[int]], jobs: int, address: str | None) -> Iterator[list[dict[str, Any]]]:
    try:
        import ray
    except ImportError:
        raise RuntimeError("the ray backend needs Ray: pip install 'bilateral-teleop[cluster]'") from None
    import bilateral

    started = False
    if not ray.is_initialized():
        if address:
            # the cluster's workers get this process's bilateral package with the work
            ray.init(address=address, runtime_env={"py_modules": [bilateral]}, log_to_driver=False)
        else:
            ray.init(num_cpus=jobs, log_to_driver=False, include_dashboard=False)
        started = True
    try:
        remote = ray.remote(sweep.run_rows)
        ref = ray.put(s)
        pending = [remote.remote(ref, c) for c in work]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for r in ready:
                yield ray.get(r)
    finally:
        if started:
            ray.shutdown()


def run(
    s: Study,
    out: Path,
    backend: str = "local",
    jobs: int = 0,
    address: str | None = None,
    progress: Callable[[str, int, int, float], None] | None = None,
) -> dict[str, Any]:
    """Run what ``out`` does not yet hold of ``s``, then write the merged rows and the summary.

    Returns:
        ``{"runs": total, "ran": this call's, "resumed": already done, "wall_s", "summary", "rows"}``.

    Raises:
        StudyMismatch: ``out`` holds another study.
        RuntimeError: The ray backend without Ray.
        ValueError: An unknown backend.
    """
    if backend not in ("local", "ray"):
        raise ValueError(f"backend {backend!r} is not one of: local, ray")
    done = prepare(s, out)
    todo = [i for i in range(s.runs) if i not in done]
    jobs = jobs or max(1, len(os.sched_getaffinity(0)))
    work = chunks(todo, jobs)
    t0 = time.perf_counter()
    stream = _local(s, work, jobs) if backend == "local" else _ray(s, work, jobs, address)
    ran = 0
    for rows in stream:
        write_part(out, rows)
        ran += len(rows)
        if progress is not None:
            progress(f"run {len(done) + ran}/{s.runs}", ran - 1, len(todo), 1.0)
    wall_s = time.perf_counter() - t0
    rows = read_rows(out)
    summary = sweep.summarise(s, rows)
    import pyarrow.parquet as pq

    tmp = out / "runs.tmp"
    pq.write_table(_table(rows), tmp)
    os.replace(tmp, out / "runs.parquet")
    (out / "summary.json").write_text(
        json.dumps({"study": s.describe()["name"], "runs": len(rows), "points": summary}, indent=1, default=str),
        encoding="utf-8",
    )
    (out / "summary.md").write_text(sweep.render_markdown(s, summary) + "\n", encoding="utf-8")
    _plot(s, rows, out / "verdicts.png")
    return {"runs": s.runs, "ran": ran, "resumed": len(done), "wall_s": wall_s, "summary": summary, "rows": rows}


def _plot(s: Study, rows: list[dict[str, Any]], path: Path) -> bool:
    """Each random input against the run's largest |delta P|, coloured by verdict (matplotlib
    optional: without it, no figure, and a line says so)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("no verdicts.png: matplotlib is not installed (pip install matplotlib)", file=sys.stderr)
        return False
    keys = [k for k, d in s.random if d.kind != "choice"] or [k for k, _ in s.grid][:1]
    if not keys:
        return False
    colours = {"stable": "tab:green", "sustained": "tab:olive", "bouncing": "tab:orange", "divergent": "tab:red"}
    fig, axes = plt.subplots(1, len(keys), figsize=(4 * len(keys), 3.2), squeeze=False)
    for ax, k in zip(axes[0], keys, strict=True):
        for v, c in colours.items():
            pts = [(r[k], r["max_abs_delta_p_bar"]) for r in rows if r.get("verdict") == v]
            if pts:
                xs, ys = zip(*pts, strict=True)
                ax.scatter(xs, ys, s=8, c=c, label=f"{v} ({len(pts)})")
        ax.set_xlabel(k)
        ax.set_ylabel("max |delta P| [bar]")
        ax.legend(fontsize=7)
    fig.suptitle(f"{s.name}: {len(rows)} runs")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True
