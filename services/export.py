"""`teleop export`: a recording as a dataset that learning code reads (LeRobot v3, Parquet, CSV).

Every format keeps the force at its native rate. ``parquet`` and ``csv`` are the full-rate tables, one
per station (every tick, every recorded field). ``lerobot`` is the LeRobot v3 layout::

    meta/info.json                              features, fps, counts, paths
    meta/tasks.parquet                          one task per scenario name
    meta/episodes/chunk-000/file-000.parquet    one row per episode (a scenario start to the next)
    meta/stats.json                             per-feature min, max, mean, std
    data/chunk-000/file-000.parquet             frames at --fps
    native/chunk-000/file-000.parquet           every tick of both stations, with the index of its frame

A frame holds ``observation.state`` (both arms' angle and velocity, the estimated and true torques),
``action`` (the master's command to the slave: its angle and velocity, as sent), and windowed force
features over the ticks since the previous frame (``observation.effort.{mean,min,max}`` of each arm's
estimated torque), so what happened between frames is summarised there and kept whole in ``native/``.

Stations are aligned by the recording's log time (the one clock every kind of recording shares): a
frame takes each station's newest tick at or before the frame's time.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from bilateral.record import FIELDS
from services.recording.reader import read

FORMATS = ("lerobot", "parquet", "csv")
SIDES = ("master", "slave")
#: observation.state, per side present (names in the dataset are ``<side>.<field>``).
STATE = ("theta_rad", "omega_rad_s", "tau_hat_nm", "tau_ext_nm")
ACTION = ("theta_rad", "omega_rad_s")  # the master's, as it commands the slave
CHUNK = "chunk-000/file-000.parquet"
INDEX_COLUMNS = ("frame_index", "episode_index", "index", "task_index")


class Recording:
    """The per-tick state of each station (columns), their log times, and the scenario starts."""

    def __init__(self, path: str | Path) -> None:
        rows: dict[str, list[dict[str, Any]]] = {s: [] for s in SIDES}
        ns: dict[str, list[int]] = {s: [] for s in SIDES}
        starts_ops: list[tuple[int, str]] = []
        starts_events: list[tuple[int, str]] = []
        topics = {f"/{s}/state" for s in SIDES} | {"/master/op", "/events"}
        for topic, log_ns, msg in read(path, topics):
            if topic.endswith("/state"):
                side = topic.split("/")[1]
                rows[side].append(msg)
                ns[side].append(log_ns)
            elif topic == "/master/op" and msg.get("op") == "start_task":
                starts_ops.append((log_ns, str(msg["args"].get("name", "?"))))
            elif topic == "/events" and msg.get("kind") == "scenario" and msg.get("side") == "master":
                starts_events.append((log_ns, str((msg.get("detail") or {}).get("scenario", "?"))))
        self.sides = [s for s in SIDES if rows[s]]
        if not self.sides:
            raise ValueError(f"{path}: no station state in this recording (nothing to export)")
        self.ns = {s: np.asarray(ns[s], dtype=np.int64) for s in self.sides}
        self.fields = {s: [k for k in ("tick", *FIELDS) if k in rows[s][0]] for s in self.sides}
        self.columns = {
            s: {k: np.array([_num(r.get(k)) for r in rows[s]], dtype=np.float64) for k in self.fields[s] if k != "tick"}
            for s in self.sides
        }
        for s in self.sides:
            self.columns[s]["tick"] = np.array([int(r.get("tick", i)) for i, r in enumerate(rows[s])], dtype=np.int64)
        self.starts = sorted(starts_events or starts_ops)

    def episodes(self) -> list[tuple[int, int, str]]:
        """(start ns, end ns, task) for each scenario start; ticks before the first are one
        ``manual`` episode; the last runs to the end of the recording."""
        t0 = min(int(self.ns[s][0]) for s in self.sides)
        t1 = max(int(self.ns[s][-1]) for s in self.sides)
        starts = [(n, name) for n, name in self.starts if t0 <= n <= t1]
        if not starts or starts[0][0] > t0:
            starts.insert(0, (t0, "manual"))
        return [(n, starts[i + 1][0] if i + 1 < len(starts) else t1 + 1, name) for i, (n, name) in enumerate(starts)]


def _num(x: Any) -> float:
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else math.nan


def native_table(rec: Recording, side: str) -> Any:
    """Every tick of one station: log time and every recorded field."""
    import pyarrow as pa

    cols = {"log_time_ns": pa.array(rec.ns[side])}
    for k in rec.fields[side]:
        cols[k] = pa.array(rec.columns[side][k])
    return pa.table(cols)


def write_tables(rec: Recording, out: Path, fmt: str) -> list[Path]:
    """``parquet`` or ``csv``: one full-rate table per station, ``<out>_<side>.<ext>``."""
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    written = []
    for side in rec.sides:
        path = out.with_name(f"{out.name}_{side}.{fmt}")
        table = native_table(rec, side)
        if fmt == "parquet":
            pq.write_table(table, path)
        else:
            pcsv.write_csv(table, path)
        written.append(path)
    return written


def write_lerobot(rec: Recording, root: Path, fps: float, robot_type: str = "apam_bilateral_1dof") -> dict[str, Any]:
    """The LeRobot v3 layout under ``root``; returns info.json's content."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not (0 < fps <= 1000):
        raise ValueError(f"--fps {fps:g}: give 0 < fps <= 1000")
    names = [f"{s}.{k}" for s in rec.sides for k in STATE]
    action_names = [f"master.{k}" for k in ACTION] if "master" in rec.sides else []
    effort_names = [f"{s}.tau_hat_nm" for s in rec.sides]
    tasks: dict[str, int] = {}
    frames: dict[str, list[Any]] = {
        k: []
        for k in (
            "observation.state",
            "action",
            "observation.effort.mean",
            "observation.effort.min",
            "observation.effort.max",
            "timestamp",
            "frame_index",
            "episode_index",
            "index",
            "task_index",
        )
    }
    native_frame = {s: np.full(rec.ns[s].size, -1, dtype=np.int64) for s in rec.sides}
    native_episode = {s: np.full(rec.ns[s].size, -1, dtype=np.int64) for s in rec.sides}
    episodes = []
    step = int(round(1e9 / fps))
    index = 0
    for e, (t0, t1, task) in enumerate(rec.episodes()):
        ti = tasks.setdefault(task, len(tasks))
        k_end = int(math.ceil((t1 - t0) * fps / 1e9)) + 1
        times = t0 + np.round(np.arange(k_end) * (1e9 / fps)).astype(np.int64)
        times = times[times < t1]
        at = {s: np.searchsorted(rec.ns[s], times, side="right") - 1 for s in rec.sides}
        keep = np.all([at[s] >= 0 for s in rec.sides], axis=0)  # a frame needs every station's state
        times = times[keep]
        at = {s: a[keep] for s, a in at.items()}
        # the window of frame f: the ticks after the previous frame's time, up to its own
        lo = {s: np.searchsorted(rec.ns[s], times - step, side="right") for s in rec.sides}
        first = index
        for s in rec.sides:
            ticks = (rec.ns[s] >= t0) & (rec.ns[s] < t1)
            native_episode[s][ticks] = e
            # a tick belongs to the first frame at or after it (the window that summarises it)
            pos = np.searchsorted(times, rec.ns[s][ticks], side="left")
            native_frame[s][ticks] = np.where(pos < times.size, first + pos, -1)
        for f, tn in enumerate(times):
            state = [rec.columns[s][k][at[s][f]] for s in rec.sides for k in STATE]
            action = [rec.columns["master"][k][at["master"][f]] for k in ACTION] if action_names else []
            eff = [rec.columns[s]["tau_hat_nm"][lo[s][f] : at[s][f] + 1] for s in rec.sides]
            frames["observation.state"].append(np.asarray(state, dtype=np.float32))
            frames["action"].append(np.asarray(action, dtype=np.float32))
            for stat, fn in (("mean", np.nanmean), ("min", np.nanmin), ("max", np.nanmax)):
                frames[f"observation.effort.{stat}"].append(
                    np.asarray([fn(x) if x.size and np.isfinite(x).any() else np.nan for x in eff], dtype=np.float32)
                )
            frames["timestamp"].append(np.float32((tn - times[0]) / 1e9))
            frames["frame_index"].append(f)
            frames["episode_index"].append(e)
            frames["index"].append(index)
            frames["task_index"].append(ti)
            index += 1
        episodes.append(
            {
                "episode_index": e,
                "tasks": [task],
                "length": index - first,
                "data/chunk_index": 0,
                "data/file_index": 0,
                "dataset_from_index": first,
                "dataset_to_index": index,
                "meta/episodes/chunk_index": 0,
                "meta/episodes/file_index": 0,
            }
        )
    root.mkdir(parents=True, exist_ok=True)
    for sub in ("meta/episodes/chunk-000", "data/chunk-000", "native/chunk-000"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    vec = pa.list_(pa.float32())
    table = pa.table(
        {
            "observation.state": pa.array(frames["observation.state"], type=vec),
            "action": pa.array(frames["action"], type=vec),
            **{
                f"observation.effort.{s}": pa.array(frames[f"observation.effort.{s}"], type=vec)
                for s in ("mean", "min", "max")
            },
            "timestamp": pa.array(frames["timestamp"], type=pa.float32()),
            **{k: pa.array(frames[k], type=pa.int64()) for k in INDEX_COLUMNS},
        }
    )
    pq.write_table(table, root / "data" / CHUNK)
    native = []
    for s in rec.sides:
        t = native_table(rec, s)
        t = t.rename_columns([c if c == "log_time_ns" else f"{s}.{c}" for c in t.column_names])
        native.append((s, t))
    # one full-rate table: each station's ticks, long form (a side column), with their frame and episode
    import pyarrow.compute as pc

    parts = []
    for s, t in native:
        cols = {"side": pa.array([s] * t.num_rows), "log_time_ns": t.column("log_time_ns")}
        cols["episode_index"] = pa.array(native_episode[s])
        cols["index"] = pa.array(native_frame[s])  # the frame (data row) whose window holds the tick; -1: none
        for c in t.column_names[1:]:
            cols[c.split(".", 1)[1]] = t.column(c)
        parts.append(pa.table(cols))
    full = pa.concat_tables(parts, promote_options="default")
    full = full.take(pc.sort_indices(full, sort_keys=[("log_time_ns", "ascending"), ("side", "ascending")]))
    pq.write_table(full, root / "native" / CHUNK)
    pq.write_table(
        pa.table({"task_index": pa.array(list(tasks.values()), pa.int64()), "task": pa.array(list(tasks))}),
        root / "meta" / "tasks.parquet",
    )
    pq.write_table(pa.Table.from_pylist(episodes), root / "meta" / "episodes" / CHUNK)

    def vec_feature(n: list[str]) -> dict[str, Any]:
        return {"dtype": "float32", "shape": [len(n)], "names": n}

    info = {
        "codebase_version": "v3.0",
        "robot_type": robot_type,
        "total_episodes": len(episodes),
        "total_frames": index,
        "total_tasks": len(tasks),
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 500,
        "fps": fps,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": None,
        "native_path": "native/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "native_rate_hz": _rate(rec),
        "features": {
            "observation.state": vec_feature(names),
            "action": vec_feature(action_names),
            "observation.effort.mean": vec_feature(effort_names),
            "observation.effort.min": vec_feature(effort_names),
            "observation.effort.max": vec_feature(effort_names),
            "timestamp": {"dtype": "float32", "shape": [1], "names": None},
            "frame_index": {"dtype": "int64", "shape": [1], "names": None},
            "episode_index": {"dtype": "int64", "shape": [1], "names": None},
            "index": {"dtype": "int64", "shape": [1], "names": None},
            "task_index": {"dtype": "int64", "shape": [1], "names": None},
        },
    }
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=2) + "\n")
    stats: dict[str, Any] = {}
    for k in ("observation.state", "action", *(f"observation.effort.{w}" for w in ("mean", "min", "max"))):
        a = np.array(frames[k], dtype=np.float64).reshape(len(frames[k]), -1)
        if a.size:
            stats[k] = {
                f: getattr(np, f"nan{f}")(a, axis=0).tolist() if np.isfinite(a).any() else []
                for f in ("min", "max", "mean", "std")
            }
    (root / "meta" / "stats.json").write_text(json.dumps(stats, indent=2, allow_nan=True) + "\n")
    return info


def _rate(rec: Recording) -> float:
    t = rec.columns[rec.sides[0]].get("t_s")
    if t is None or t.size < 2:
        return math.nan
    d = np.diff(t)
    d = d[np.isfinite(d) & (d > 0)]
    return float(1.0 / np.median(d)) if d.size else math.nan


def export(path: str | Path, fmt: str, out: str | Path | None = None, fps: float = 30.0) -> list[Path]:
    """Export ``path`` as ``fmt``; the files or the directory written."""
    if fmt not in FORMATS:
        raise ValueError(f"--format {fmt!r}: one of {', '.join(FORMATS)}")
    src = Path(path)
    rec = Recording(src)
    if fmt == "lerobot":
        root = Path(out) if out else src.with_suffix("")
        write_lerobot(rec, root, fps)
        return [root]
    base = Path(out) if out else src.with_suffix("")
    return write_tables(rec, base, fmt)
