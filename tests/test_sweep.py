"""Studies (`teleop experiment sweep`): reproducible draws, hostile study files, Parquet rows,
resume after an interruption, and the Ray backend giving the local backend's rows."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from bilateral import sweep
from bilateral.config import SimConfig
from bilateral.params import ConfigError
from services.testbed.rig import wait_until

ROOT = Path(__file__).resolve().parents[1]

#: A study small enough for the suite: 3 s holds on the soft wall at 250 ms, 2 couplings x 3 draws.
STUDY = """
name = "suite"
seed = 11
draws = 3

[base]
scenario = "contact-soft"
scenarios = { hold_s = 1.0 }
link = { m2s_delay_s = 0.25, s2m_delay_s = 0.25 }

[vary]
"slave_rig.inertia_factor" = { pm = 0.10 }
"slave_rig.muscle_f_factor" = { pm = 0.10 }
"slave_rig.t_fill_s" = { normal = [0.027, 0.003] }
"coupling.kind" = ["direct", "mmt"]
"""


def _study(text: str = STUDY) -> sweep.Study:
    return sweep.parse_study(text, "suite.toml")


def test_a_run_is_its_seed_and_index_alone_and_draws_stay_in_their_support() -> None:
    a, b = _study(), _study()
    assert a.runs == 6 and len(a.points) == 2 and a.identity() == b.identity()
    base = SimConfig().slave_rig.inertia_factor
    for i in range(a.runs):
        assert a.inputs(i) == b.inputs(i)  # another process or machine draws the same
        x = a.inputs(i)
        assert abs(x["slave_rig.inertia_factor"] / base - 1.0) <= 0.10
        assert abs(x["slave_rig.muscle_f_factor"] - 1.0) <= 0.10
        assert x["coupling.kind"] == ("direct" if i < 3 else "mmt")
        cfg = a.config(i)
        assert cfg.slave_rig.inertia_factor == x["slave_rig.inertia_factor"]
        assert cfg.coupling.kind == x["coupling.kind"] and cfg.link.m2s_delay_s == 0.25
    # the draws differ from run to run, and another seed draws others
    assert len({a.inputs(i)["slave_rig.inertia_factor"] for i in range(a.runs)}) == a.runs
    other = _study(STUDY.replace("seed = 11", "seed = 12"))
    assert other.inputs(0) != a.inputs(0) and other.identity() != a.identity()
    # a normal draw outside its parameter's range is clipped into it
    wide = sweep.study({"slave_rig.t_fill_s": {"normal": [0.0, 1.0]}}, draws=200)
    assert all(0.0 < wide.inputs(i)["slave_rig.t_fill_s"] <= 1.0 for i in range(200))


#: A broken study and what the error must name.
HOSTILE: dict[str, tuple[str, str]] = {
    "not toml": ("name = [", "not valid TOML"),
    "unknown top key": (STUDY + "\nrepeat = 2\n", "repeat"),
    "no vary": ('name = "x"\n', "vary"),
    "unknown group": ('[vary]\n"sleeve.x" = [1]\n', "sleeve"),
    "unknown parameter": ('[vary]\n"slave_rig.wobble" = [1]\n', "wobble"),
    "grid value out of range": ('[vary]\n"slave_rig.inertia_factor" = [0.5, 50.0]\n', "inertia_factor"),
    "grid of wrong type": ('[vary]\n"coupling.kind" = ["direct", "telepathy"]\n', "telepathy"),
    "unknown distribution": ('[vary]\n"slave_rig.coulomb_nm" = { cauchy = [0, 1] }\n', "cauchy"),
    "two distributions": ('[vary]\n"slave_rig.coulomb_nm" = { pm = 0.1, uniform = [0, 1] }\n', "one distribution"),
    "pm of 1": ('[vary]\n"slave_rig.coulomb_nm" = { pm = 1.0 }\n', "fraction"),
    "pm negative": ('[vary]\n"slave_rig.coulomb_nm" = { pm = -0.1 }\n', "fraction"),
    "uniform reversed": ('[vary]\n"slave_rig.coulomb_nm" = { uniform = [0.1, 0.0] }\n', "lo <= hi"),
    "uniform nan": ('[vary]\n"slave_rig.coulomb_nm" = { uniform = [0.0, nan] }\n', "finite"),
    "uniform inf": ('[vary]\n"slave_rig.coulomb_nm" = { uniform = [0.0, inf] }\n', "finite"),
    "uniform beyond range": ('[vary]\n"slave_rig.coulomb_nm" = { uniform = [0.0, 1e9] }\n', "coulomb_nm"),
    "normal sd negative": ('[vary]\n"slave_rig.coulomb_nm" = { normal = [0.05, -1] }\n', "sd >= 0"),
    "normal one arg": ('[vary]\n"slave_rig.coulomb_nm" = { normal = [0.05] }\n', "normal takes"),
    "string numbers": ('[vary]\n"slave_rig.coulomb_nm" = { uniform = ["0", "1"] }\n', "finite"),
    "empty grid": ('[vary]\n"coupling.kind" = []\n', "empty"),
    "seed negative": ('seed = -1\n[vary]\n"coupling.kind" = ["direct"]\n', "seed"),
    "seed bool": ('seed = true\n[vary]\n"coupling.kind" = ["direct"]\n', "seed"),
    "draws zero": ('draws = 0\n[vary]\n"slave_rig.coulomb_nm" = { pm = 0.1 }\n', "draws"),
    "draws huge": ('draws = 10000000\n[vary]\n"slave_rig.coulomb_nm" = { pm = 0.1 }\n', "runs is more"),
    "name with a path": ('name = "../../etc"\n[vary]\n"coupling.kind" = ["direct"]\n', "name"),
    "vary the seed": ('[vary]\n"seed" = [1, 2]\n', "seed"),
    "base not a table": ('base = 3\n[vary]\n"coupling.kind" = ["direct"]\n', "base"),
    "base out of range": ('[base]\nlink = { loss = 2.0 }\n[vary]\n"coupling.kind" = ["direct"]\n', "loss"),
}


@pytest.mark.parametrize("name", list(HOSTILE))
def test_a_broken_study_is_refused_naming_what(name: str) -> None:
    text, what = HOSTILE[name]
    with pytest.raises(ConfigError, match=None) as e:
        sweep.parse_study(text, "bad.toml")
    assert what in str(e.value), (name, str(e.value))


def _teleop(*args: str, **kw: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=600, **kw
    )


def _rows(out: Path) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    return pq.read_table(out / "runs.parquet").to_pylist()


def _equal(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> None:
    assert [r["run"] for r in a] == [r["run"] for r in b]
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            same = x[k] == y[k] or (isinstance(x[k], float) and math.isnan(x[k]) and math.isnan(y[k]))
            assert same, (x["run"], k, x[k], y[k])


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, subprocess.CompletedProcess[str]]:
    """The suite's study run once, whole, by the command a user types."""
    d = tmp_path_factory.mktemp("sweep")
    (d / "study.toml").write_text(STUDY, encoding="utf-8")
    out = d / "whole"
    r = _teleop("experiment", "sweep", "--study", str(d / "study.toml"), "--out", str(out), "--jobs", "2")
    assert r.returncode == 0, r.stderr
    return d, out, r


def test_a_study_writes_one_parquet_row_per_run_and_a_summary_with_intervals(
    finished: tuple[Path, Path, subprocess.CompletedProcess[str]],
) -> None:
    d, out, r = finished
    rows = _rows(out)
    s = _study()
    assert [x["run"] for x in rows] == list(range(6))
    for x in rows:
        assert x["verdict"] in sweep.VERDICTS
        assert x["slave_rig.inertia_factor"] == s.inputs(x["run"])["slave_rig.inertia_factor"]
        assert isinstance(x["l2_ms_deg"], float) and 0.0 < x["l2_ms_deg"] < 20.0
        assert isinstance(x["transparency.steady_force_error_pct"], float)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 6 and len(summary["points"]) == 2
    for p in summary["points"]:
        rates = p["verdicts"]
        assert sum(v["count"] for v in rates.values()) == 3
        for v in rates.values():
            lo, hi = v["ci95"]
            assert 0.0 <= lo <= v["rate"] <= hi <= 1.0
    assert "| coupling.kind | runs |" in r.stdout and "95 % CI" in r.stdout
    assert (out / "summary.md").exists() and (out / "study.json").exists()
    if (out / "verdicts.png").exists():
        assert (out / "verdicts.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the same study from flags instead of a file
    flags = sweep.study(
        {
            "slave_rig.inertia_factor": {"pm": 0.1},
            "slave_rig.muscle_f_factor": {"pm": 0.1},
            "slave_rig.t_fill_s": {"normal": [0.027, 0.003]},
            "coupling.kind": ["direct", "mmt"],
        },
        sweep.parse_study(STUDY).base,
        "suite",
        11,
        3,
    )
    assert flags.identity() == s.identity()


#: The study the interruption stops: 200 runs, in chunks of 25 with one job, about 16 ms a run
#: compiled, so a Ctrl-C after the first part finds seconds of runs still to do. (With the suite's 6
#: runs in chunks of 2, a fast machine finished the other 4 between the first part and the signal.)
BIG = STUDY.replace("draws = 3", "draws = 100")
BIG_RUNS = 200


def test_an_interrupted_study_resumes_without_redoing_its_finished_runs(tmp_path: Path) -> None:
    d = tmp_path
    (d / "study.toml").write_text(BIG, encoding="utf-8")
    assert _study(BIG).runs == BIG_RUNS
    whole = d / "whole"
    r = _teleop("experiment", "sweep", "--study", str(d / "study.toml"), "--out", str(whole), "--jobs", "2")
    assert r.returncode == 0, r.stderr
    out = d / "interrupted"
    cmd = [sys.executable, "-m", "services.cli", "experiment", "sweep", "--study", str(d / "study.toml")]
    cmd += ["--out", str(out), "--jobs", "1"]
    # Ctrl-C's default action in the command, even where this suite runs with SIGINT ignored (a
    # background job of a non-interactive shell: the ignored disposition is inherited through exec)
    p = subprocess.Popen(
        cmd,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    # the first whole part (a glob: no time lost reading it), or the command's end
    wait_until(lambda: p.poll() is not None or list(out.glob("parts/part-*.parquet")), 100.0, 0.05, "a first part")
    assert p.poll() is None, p.communicate()
    os.killpg(p.pid, signal.SIGINT)  # Ctrl-C (to the command and its workers) after the first part
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err[-2000:]
    assert "interrupted:" in err and "the same command resumes" in err, err[-2000:]
    parts = list((out / "parts").glob("*"))
    assert parts and all(x.suffix == ".parquet" for x in parts), parts  # whole parts only, no temporaries
    before = len(sweep_done(out))
    print(f"interrupted after {before} of {BIG_RUNS} runs")
    assert 1 <= before < BIG_RUNS, before
    r = _teleop("experiment", "sweep", "--study", str(d / "study.toml"), "--out", str(out), "--jobs", "2")
    assert r.returncode == 0, r.stderr
    assert f"resumed: {before} runs were done already, {BIG_RUNS - before} run now" in r.stderr
    _equal(_rows(out), _rows(whole))
    # a third start has nothing left to run
    r = _teleop("experiment", "sweep", "--study", str(d / "study.toml"), "--out", str(out), "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["ran"] == 0


def sweep_done(out: Path) -> set[int]:
    from services.sweep import done_runs

    return done_runs(out) if (out / "parts").exists() else set()


def test_another_study_on_the_same_folder_is_refused_and_changes_nothing(
    finished: tuple[Path, Path, subprocess.CompletedProcess[str]],
) -> None:
    d, whole, _ = finished
    other = d / "other.toml"
    other.write_text(STUDY.replace("seed = 11", "seed = 99"), encoding="utf-8")
    before = {p.name: p.stat().st_mtime_ns for p in whole.rglob("*")}
    r = _teleop("experiment", "sweep", "--study", str(other), "--out", str(whole))
    assert r.returncode == 2
    assert "holds the results of another study" in r.stderr and "--out" in r.stderr
    assert {p.name: p.stat().st_mtime_ns for p in whole.rglob("*")} == before
    # and a broken study file says what, in one line, with exit 2
    bad = d / "bad.toml"
    bad.write_text('[vary]\n"slave_rig.coulomb_nm" = { pm = 3 }\n', encoding="utf-8")
    r = _teleop("experiment", "sweep", "--study", str(bad))
    assert r.returncode == 2 and "fraction" in r.stderr and "Traceback" not in r.stderr


def test_the_ray_backend_gives_the_local_backends_rows(
    finished: tuple[Path, Path, subprocess.CompletedProcess[str]],
) -> None:
    try:
        import ray  # noqa: F401
    except ImportError:
        pytest.skip("ray is not installed (pip install '.[cluster]'): the ray backend cannot be compared")
    d, whole, _ = finished
    out = d / "ray"
    # no --address: the backend starts a local Ray head of its own and stops it after. One CPU: this
    # lane runs beside the real-time lane's stations, and a head of 2 (two workers at full speed and
    # Ray's daemons) starved them into link trips in three of four runs today (the whole study ran on 2)
    cmd = ["experiment", "sweep", "--study", str(d / "study.toml"), "--out", str(out), "--backend", "ray"]
    r = _teleop(*cmd, "--jobs", "1")
    assert r.returncode == 0, r.stderr[-3000:]
    _equal(_rows(out), _rows(whole))
