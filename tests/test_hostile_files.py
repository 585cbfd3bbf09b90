"""Hostile files and input: each gets a one-line error, bounded memory, and loses nothing.

Old code: a 34.8 kB MCAP holding one 1 GiB message took `report`, `replay --verify` and
`--publish` to 3.1 GB; wrong-shaped /config or states and TOML nested 5000 deep ended in
tracebacks; `--record` overwrote an existing file and followed symlinks; two recorders started in
the same second both reported success into one corrupted file.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Schema

from services.recording import MAX_CHUNK_BYTES, McapFile, create, unique
from services.testbed.rig import ROOT, teleop


def one_line(proc: subprocess.CompletedProcess[str]) -> str:
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert proc.returncode != 0 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    return lines[-1]


def bomb(path: Path, message_bytes: int = 2**30) -> None:
    """A valid MCAP header, then one zstd chunk that holds a schema, a channel and one message of
    ``message_bytes`` zeros: compressed, the whole file is a few tens of kB."""
    head = RecordBuilder()
    Schema(id=1, name="teleop.Config", encoding="jsonschema", data=b"{}").write(head)
    Channel(id=1, schema_id=1, topic="/config", message_encoding="json", metadata={}).write(head)
    prefix = head.end()
    msg_header = (
        bytes([0x05])
        + (2 + 4 + 8 + 8 + message_bytes).to_bytes(8, "little")
        + (1).to_bytes(2, "little")
        + (0).to_bytes(4, "little")
        + (0).to_bytes(8, "little")
        + (0).to_bytes(8, "little")
    )
    cctx = zstandard.ZstdCompressor(level=3).compressobj()
    parts = [cctx.compress(prefix + msg_header)]
    zeros = bytes(16 * 2**20)
    for _ in range(message_bytes // len(zeros)):
        parts.append(cctx.compress(zeros))
    parts.append(cctx.flush())
    out = RecordBuilder()
    out.write(b"\x89MCAP0\r\n")
    Header(profile="", library="hostile").write(out)
    Chunk(
        compression="zstd",
        data=b"".join(parts),
        message_end_time=0,
        message_start_time=0,
        uncompressed_crc=0,
        uncompressed_size=len(prefix) + len(msg_header) + message_bytes,
    ).write(out)
    DataEnd(data_section_crc=0).write(out)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(out)
    out.write(b"\x89MCAP0\r\n")
    path.write_bytes(out.end())


def peak_rss_mb(args: list[str]) -> tuple[subprocess.CompletedProcess[str], float]:
    """Run a teleop command in a child; (its result, its peak resident memory in MB)."""
    code = (
        "import resource, subprocess, sys; p = subprocess.run(sys.argv[1:], capture_output=True, text=True); "
        "sys.stdout.write(p.stdout); sys.stderr.write(p.stderr); "
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, file=sys.stderr); sys.exit(p.returncode)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, sys.executable, "-m", "services.cli", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    *rest, peak = proc.stderr.strip().splitlines()
    return subprocess.CompletedProcess(proc.args, proc.returncode, proc.stdout, "\n".join(rest)), int(peak) / 1024


@pytest.mark.parametrize(
    "command",
    [["report"], ["replay", "--verify"], ["replay", "--publish", "--wait", "0", "--connect", "tcp/127.0.0.1:1"]],
)
def test_a_decompression_bomb_is_refused_in_bounded_memory(tmp_path: Path, command: list[str]) -> None:
    f = tmp_path / "bomb.mcap"
    bomb(f)
    proc, peak = peak_rss_mb([*command[:1], str(f), *command[1:]])
    line = one_line(proc)
    print(
        f"{' '.join(command)} on a {f.stat().st_size / 1e3:.1f} kB file of one 1 GiB message: peak RSS "
        f"{peak:.0f} MB; {line}"
    )
    assert "more than this reader holds" in line or "more than" in line
    assert peak < 400.0  # (old code: 3.1 GB)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss < 2**21  # and this test itself stayed small


def recording_with(tmp_path: Path, config: object, state: dict[str, object] | None = None) -> Path:
    f = tmp_path / "shaped.mcap"
    m = McapFile(f)
    m.write("/config", 0, {"software_version": "x", "host": "h", "sides": ["master"], "dt_s": 0.005, "config": config})
    if state is not None:
        m.write("/master/state", 0, state)
    m.close()
    return f


@pytest.mark.parametrize(
    "config,state",
    [
        ([1, 2, 3], None),  # /config's configuration is not a table
        ({"master": [1]}, None),  # a section that is not a table
        ({"nominal": {"p0_bar": "x" * 100_000}}, None),  # a value of the wrong type, long
        ({}, {"tick": "zero", "theta_rad": [1]}),  # a state of the wrong shape (dropped) and nothing else
    ],
)
@pytest.mark.parametrize("command", [["report"], ["replay", "--verify"]])
def test_wrong_shaped_recordings_get_one_line(
    tmp_path: Path, config: object, state: dict[str, object] | None, command: list[str]
) -> None:
    f = recording_with(tmp_path, config, state)
    line = one_line(teleop(command[0], str(f), *command[1:]))
    print(line[:160])
    assert len(line) < 400


def test_toml_nested_5000_deep_gets_one_line(tmp_path: Path) -> None:
    f = tmp_path / "deep.toml"
    f.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    proc = teleop("sim", "--config", str(f), "--duration", "0.1")
    line = one_line(proc)
    assert proc.returncode == 2 and "nested deeper" in line, line


def test_record_refuses_to_overwrite_or_follow_a_symlink(tmp_path: Path) -> None:
    existing = tmp_path / "run.mcap"
    existing.write_bytes(b"precious")
    line = one_line(teleop("sim", "--duration", "0.1", "--record", str(existing), "--quiet"))
    assert "exists" in line and "--overwrite" in line
    assert existing.read_bytes() == b"precious"
    target = tmp_path / "elsewhere.txt"
    target.write_text("not yours")
    link = tmp_path / "link.mcap"
    link.symlink_to(target)
    line = one_line(teleop("sim", "--duration", "0.1", "--record", str(link), "--quiet", "--overwrite"))
    assert "symbolic link" in line
    assert target.read_text() == "not yours"
    ok = teleop("sim", "--duration", "0.1", "--record", str(existing), "--quiet", "--overwrite")
    assert ok.returncode == 0, ok.stderr
    assert existing.read_bytes()[:5] == b"\x89MCAP"
    # the writer itself refuses too (a file that appeared after the check, a link swapped in)
    with pytest.raises(FileExistsError):
        create(existing)
    with pytest.raises(FileExistsError):
        create(link, overwrite=True)


def test_two_recorders_started_in_the_same_second_write_two_files(tmp_path: Path) -> None:
    base = tmp_path / "rig_20260101-000000.mcap"
    first = unique(base)
    f1 = create(first)
    second = unique(base)
    f2 = create(second)
    assert first != second and {first.name, second.name} == {base.name, "rig_20260101-000000_2.mcap"}
    f1.close()
    f2.close()
    assert os.path.exists(first) and os.path.exists(second)
    json.dumps([str(first), str(second)])
    assert MAX_CHUNK_BYTES >= 512 * 1024  # the writer's own chunks always fit
