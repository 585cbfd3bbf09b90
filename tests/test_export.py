"""`teleop export`: a recording as a LeRobot v3 dataset, Parquet or CSV, read back with pyarrow alone
and checked against the recording itself (counts, timestamps, values)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bilateral.config import SimConfig, apply
from bilateral.params import as_dict
from bilateral.simulator import Simulation
from services.recording import write_simulation
from services.recording.reader import read
from services.testbed.rig import ROOT

pa = pytest.importorskip("pyarrow", reason="pyarrow is not installed (pip install -e '.[test]')")
pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow is not installed")
pcsv = pytest.importorskip("pyarrow.csv", reason="pyarrow is not installed")


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two episodes: 1.5 s of contact-soft, then free space started mid-run (as a user would)."""
    cfg = apply(SimConfig(), {"scenario": "contact-soft", "duration_s": 3.0})
    sim = Simulation(cfg, keep_log=True)
    try:
        while sim.k < sim.n:
            if sim.k == 300:
                for side in ("master", "slave"):
                    sim.perform(side, "start_task", {"name": "free-space", "wall": None, "now_s": sim.k * sim.dt})
            sim.step()
        path = tmp_path_factory.mktemp("export") / "run.mcap"
        write_simulation(path, as_dict(cfg), cfg.dt_s, {s: sim.records[s].rows for s in sim.records}, sim.logs)
    finally:
        sim.close()
    return path


def recorded_states(path: Path) -> dict[str, tuple[np.ndarray, list[dict]]]:
    out: dict[str, tuple[list[int], list[dict]]] = {"master": ([], []), "slave": ([], [])}
    for topic, ns, msg in read(path, {"/master/state", "/slave/state"}):
        side = topic.split("/")[1]
        out[side][0].append(ns)
        out[side][1].append(msg)
    return {s: (np.asarray(ns), msgs) for s, (ns, msgs) in out.items()}


def teleop(*args: str) -> str:
    r = subprocess.run([sys.executable, "-m", "services.cli", *args], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


def test_lerobot_dataset_matches_its_recording(recording: Path, tmp_path: Path) -> None:
    root = tmp_path / "ds"
    teleop("export", str(recording), "--format", "lerobot", "--fps", "30", "--out", str(root))
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 30
    data = pq.read_table(root / info["data_path"].format(chunk_index=0, file_index=0)).to_pydict()
    episodes = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    tasks = pq.read_table(root / "meta" / "tasks.parquet").to_pylist()
    native = pq.read_table(root / "native" / "chunk-000" / "file-000.parquet").to_pydict()

    # episodes from the scenario starts: contact-soft for 1.5 s, then free space for 1.5 s
    assert [e["tasks"] for e in episodes] == [["contact-soft"], ["free-space"]]
    assert {t["task"] for t in tasks} == {"contact-soft", "free-space"}
    assert [e["length"] for e in episodes] == [45, 45]  # 1.5 s at 30 fps each
    n = len(data["index"])
    assert n == info["total_frames"] == sum(e["length"] for e in episodes)
    assert data["index"] == list(range(n))
    for e in episodes:
        lo, hi = e["dataset_from_index"], e["dataset_to_index"]
        assert set(data["episode_index"][lo:hi]) == {e["episode_index"]}
        assert data["frame_index"][lo:hi] == list(range(hi - lo))
        ts = np.asarray(data["timestamp"][lo:hi])
        assert ts[0] == 0.0 and np.all(np.diff(ts) > 0)
        np.testing.assert_allclose(np.diff(ts), 1 / 30, rtol=1e-4)

    # every value is the recording's: a frame holds each arm's newest tick at its time
    states = recorded_states(recording)
    names = info["features"]["observation.state"]["names"]
    assert names[:2] == ["master.theta_rad", "master.omega_rad_s"] and "slave.tau_hat_nm" in names
    starts = [ns for _, ns, m in read(recording, {"/master/op"}) if m["op"] == "start_task"]
    assert len(starts) == 2
    for i in range(n):
        frame_ns = starts[data["episode_index"][i]] + int(round(data["timestamp"][i] * 1e9))
        for j, name in enumerate(names):
            side, field = name.split(".")
            ns, msgs = states[side]
            k = int(np.searchsorted(ns, frame_ns + 1000, side="right")) - 1  # float32 timestamps: within 1 µs
            want = msgs[k][field]
            got = data["observation.state"][i][j]
            if want is None:
                assert got != got  # NaN stays NaN
            else:
                assert got == pytest.approx(np.float32(want), rel=1e-6, abs=1e-12), (i, name)
        assert data["action"][i][0] == pytest.approx(np.float32(states["master"][1][k]["theta_rad"]), abs=1e-12)

    # the full-rate table beside it: every tick of both stations, values exact
    assert len(native["side"]) == len(states["master"][1]) + len(states["slave"][1]) == 1200
    assert info["native_rate_hz"] == pytest.approx(200.0)
    for side in ("master", "slave"):
        rows = [i for i, s in enumerate(native["side"]) if s == side]
        got = np.array([native["tau_hat_nm"][i] for i in rows])
        want = np.array([m["tau_hat_nm"] for m in states[side][1]], dtype=float)
        np.testing.assert_array_equal(got, want)
        assert np.all(np.diff([native["log_time_ns"][i] for i in rows]) > 0)
        frames = [native["index"][i] for i in rows if native["index"][i] >= 0]  # -1: after an episode's last frame
        assert frames == sorted(frames) and len(set(frames)) == n
    # the windowed force: a frame's mean estimated torque is the mean over the ticks it summarises
    m = [i for i, s in enumerate(native["side"]) if s == "master"]
    for f in (10, 50, 80):
        ticks = [native["tau_hat_nm"][i] for i in m if native["index"][i] == f]
        assert ticks and data["observation.effort.mean"][f][0] == pytest.approx(np.mean(ticks), rel=1e-5, abs=1e-9)
        assert data["observation.effort.max"][f][0] == pytest.approx(max(ticks), rel=1e-6, abs=1e-12)


def test_parquet_and_csv_tables_hold_every_tick(recording: Path, tmp_path: Path) -> None:
    states = recorded_states(recording)
    teleop("export", str(recording), "--format", "parquet", "--out", str(tmp_path / "t"))
    teleop("export", str(recording), "--format", "csv", "--out", str(tmp_path / "t"))
    for side in ("master", "slave"):
        for table in (pq.read_table(tmp_path / f"t_{side}.parquet"), pcsv.read_csv(tmp_path / f"t_{side}.csv")):
            assert table.num_rows == len(states[side][1])
            assert table.column("tick").to_pylist() == [m["tick"] for m in states[side][1]]
            want = np.array([m["theta_rad"] for m in states[side][1]], dtype=float)
            np.testing.assert_allclose(table.column("theta_rad").to_numpy(), want, rtol=1e-15, atol=0)


def test_export_refuses_what_it_cannot_read(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 64)
    r = subprocess.run(
        [sys.executable, "-m", "services.cli", "export", str(bad)], cwd=ROOT, capture_output=True, text=True
    )
    last = r.stderr.strip().splitlines()[-1]
    assert r.returncode == 2 and "Traceback" not in r.stderr and last.startswith("teleop export:"), r.stderr
    assert "no station state" in last, last
