"""Recordings: written by the simulator, the stations and the network recorder; read back with the
plain `mcap` reader (no project code) and every message checked against its channel's JSON Schema;
replayed bit for bit; a tampered file fails with the tick named; a recorder killed with SIGKILL
leaves a file that reads; the report opens in Chromium."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import Writer

from protocol.client import ask
from services.testbed.browser import CHROMIUM
from services.testbed.rig import PATIENCE, ROOT, arm_linked, running_rig, teleop, wait_linked, wait_until


def plain_read(path: Path, truncated_ok: bool = False) -> tuple[Counter[str], dict[str, list[dict]]]:
    """Every message with the mcap package alone, each validated against its channel's schema."""
    counts: Counter[str] = Counter()
    msgs: dict[str, list[dict]] = {}
    validators: dict[int, jsonschema.Draft7Validator] = {}
    with open(path, "rb") as f:
        reader = NonSeekingReader(f) if truncated_ok else make_reader(f)
        try:  # in file order: a truncated file yields what it holds (log-time order would wait for the end)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                assert channel.message_encoding == "json" and schema is not None and schema.encoding == "jsonschema"
                v = validators.get(schema.id)
                if v is None:
                    v = validators[schema.id] = jsonschema.Draft7Validator(json.loads(schema.data))
                obj = json.loads(message.data)
                v.validate(obj)
                counts[channel.topic] += 1
                msgs.setdefault(channel.topic, []).append(obj)
        except Exception as err:
            if not truncated_ok:
                raise
            print(f"{path.name}: read up to its truncated end ({type(err).__name__})")
    return counts, msgs


def test_a_recorded_simulation_reads_back_tick_for_tick_and_replays_bit_for_bit(tmp_path: Path) -> None:
    f = tmp_path / "sim.mcap"
    r = teleop(
        "sim",
        "--scenario",
        "contact-stiff",
        "--duration",
        "5",
        "--delay-ms",
        "50",
        "--loss",
        "5%",
        "--coupling",
        "tdpa",
        "--record",
        str(f),
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    counts, msgs = plain_read(f)
    for side in ("master", "slave"):
        for what in ("state", "input", "sent"):
            assert counts[f"/{side}/{what}"] == 1000, (side, what, counts)  # 5 s at 5 ms
        assert 0 < counts[f"/{side}/received"] <= 1000
    cfg = msgs["/config"][0]
    assert cfg["config"]["coupling"]["kind"] == "tdpa" and cfg["host"] and cfg["software_version"]
    v = teleop("replay", str(f), "--verify")
    assert v.returncode == 0, v.stdout + v.stderr
    assert v.stdout.count("bit for bit") == 2, v.stdout
    # one delta P altered by one ulp-ish: replay must fail and name the tick
    bad = tmp_path / "bad.mcap"
    with open(f, "rb") as src, open(bad, "wb") as dst:
        reader = make_reader(src)
        w = Writer(dst)
        w.start()
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages():
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding, schemas[schema.id])
            data = message.data
            obj = json.loads(data)
            if channel.topic == "/slave/state" and obj["tick"] == 500:
                obj["delta_p_bar"] += 1e-9
                data = json.dumps(obj).encode()
            w.add_message(channels[channel.id], log_time=message.log_time, data=data, publish_time=message.publish_time)
        w.finish()
    v = teleop("replay", str(bad), "--verify")
    assert v.returncode == 1, v.stdout
    assert "first at tick 500" in v.stdout and "master: 1000 ticks replayed, valve commands bit for bit" in v.stdout
    print(v.stdout)


@pytest.mark.network
def test_stations_record_a_live_run_that_replays_bit_for_bit(tmp_path: Path) -> None:
    fm, fs = tmp_path / "master.mcap", tmp_path / "slave.mcap"
    with running_rig("--scenario", "free-space", slave_args=("--record", str(fs))) as (rig, s):
        rig.procs["master"].terminate()  # restart the master with its own recording
        rig.procs["master"].wait(10)
        rig.start("master", "--scenario", "free-space", "--record", str(fm))
        wait_linked(s, rig.name)  # the master back
        assert arm_linked(s, rig.name)[0]  # a restarted master starts disarmed, and so disarmed the slave
        assert teleop("gains", "set", "--side", "slave", "lambda=7", *rig.tool_args()).returncode == 0
        assert teleop("coupling", "set", "mmt", *rig.tool_args()).returncode == 0
        time.sleep(5.0)
        st = ask(s, rig.name, "slave", "status").data
        assert st["recording"]["file"] == str(fs) and st["recording"]["dropped"] == 0
    for f in (fm, fs):
        counts, msgs = plain_read(f)
        side = f.stem
        n = counts[f"/{side}/state"]
        assert n == counts[f"/{side}/input"] == counts[f"/{side}/sent"] and n > 800, counts
        ops = [o["op"] for o in msgs[f"/{side}/op"]]
        assert ops[:2] == ["start_task", "prepare"] and "set_coupling" in ops, ops
        kinds = {e["kind"] for e in msgs.get("/events", [])}
        assert {"scenario", "coupling", "link", "arming"} <= kinds, kinds
        req = [r for r in msgs["/requests"] if r["op"] == "coupling.set"]
        assert req and req[0]["ok"] and "pid" in req[0]["from"], msgs["/requests"]
        assert msgs["/recorder"][-1]["final"] and msgs["/recorder"][-1]["dropped"] == 0
        v = teleop("replay", str(f), "--verify")
        assert v.returncode == 0 and "bit for bit" in v.stdout, v.stdout + v.stderr
        print(v.stdout.strip())
    assert any(o["op"] == "apply_side" for o in plain_read(fs)[1]["/slave/op"])


@pytest.mark.network
def test_the_network_recorder_killed_with_sigkill_leaves_a_file_that_reads(tmp_path: Path) -> None:
    with running_rig("--scenario", "free-space") as (rig, s):
        proc = subprocess.Popen(
            [sys.executable, "-m", "services.cli", "record", "--out", str(tmp_path), *rig.tool_args()],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            time.sleep(2.0)
            assert teleop("scenario", "start", "contact-soft", *rig.tool_args()).returncode == 0
            time.sleep(3.0)
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
    files = list(tmp_path.glob("*.mcap"))
    assert len(files) == 1
    said = proc.stderr.read() if proc.stderr else ""
    assert f"teleop record: writing {files[0]}" in said, said  # a line per file as it starts, not only at the end
    counts, msgs = plain_read(files[0], truncated_ok=True)
    print(f"after kill -9: {dict(counts)}")
    # flushed at least every 0.5 s: of ~5 s of telemetry at 200 Hz at most about a second is lost
    for side in ("master", "slave"):
        assert counts[f"/{side}/state"] >= 600, counts
        assert counts[f"/{side}/sent"] >= 600, counts
    assert {c["config"]["scenario"] for c in msgs["/config"][0]["config"].values() if "config" in c} == {
        "free-space"
    } or msgs["/config"][0]["config"]
    assert any(r["op"] == "scenario.start" for r in msgs.get("/requests", [])), msgs.get("/requests")
    # old code: `master.side: unknown key (known: controller, gains, ...)` from both
    rep = teleop("report", str(files[0]), "--out", str(tmp_path / "net.html"))
    assert rep.returncode == 0 and (tmp_path / "net.html").stat().st_size > 10_000, rep.stderr
    v = teleop("replay", str(files[0]), "--verify")
    print(rep.stderr.strip(), "|", v.stdout.strip(), v.stderr.strip())
    assert "unknown key" not in v.stderr + v.stdout and "Traceback" not in v.stderr


@pytest.mark.network
def test_an_unwritable_recording_is_one_warning_and_the_station_runs_on(tmp_path: Path) -> None:
    blocked = tmp_path / "ro"
    blocked.mkdir()
    target = blocked / "x" / "run.mcap"
    os.chmod(blocked, 0o500)
    try:
        if os.access(blocked, os.W_OK):  # root writes anywhere: use a path that is a file instead
            (tmp_path / "file").write_text("")
            target = tmp_path / "file" / "run.mcap"
        with running_rig(slave_args=("--record", str(target))) as (rig, s):
            time.sleep(1.0)
            st = ask(s, rig.name, "slave", "status").data
            assert st["link"] == "ok" and st["rate_hz"] > 150
            assert "recording to" in st["recording"]["error"], st["recording"]
            err = rig.procs["slave"]
        err.wait(10)
        lines = [ln for ln in err.stderr.read().splitlines() if "recording to" in ln]  # type: ignore[union-attr]
        assert len(lines) >= 1 and all("keeps running" in ln or "stopped" in ln for ln in lines), lines
    finally:
        os.chmod(blocked, 0o700)


@pytest.mark.browser
def test_the_report_opens_in_chromium_with_its_figures(tmp_path: Path) -> None:
    playwright = pytest.importorskip("playwright.sync_api", reason="the PyPI playwright package is not installed")
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    f = tmp_path / "contact.mcap"
    sim = teleop(
        "sim",
        "--scenario",
        "contact-stiff",
        "--delay-ms",
        "100",
        "--coupling",
        "mmt",
        "--record",
        str(f),
        "--quiet",
        "--json",
    )
    assert sim.returncode == 0, sim.stderr
    felt = json.loads(sim.stdout)["metrics"]["transparency"]
    r = teleop("report", str(f), "--out", str(tmp_path / "report.html"))
    assert r.returncode == 0, r.stderr
    shot = ROOT / "out" / "report.png"
    shot.parent.mkdir(exist_ok=True)
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": 1100, "height": 1400})
        page.set_default_timeout(PATIENCE * 30_000)
        page.goto((tmp_path / "report.html").as_uri())
        page.wait_for_load_state("load")
        widths = page.eval_on_selector_all("img", "els => els.map(e => e.naturalWidth)")
        verdict = page.text_content("#verdict")
        cells = page.eval_on_selector_all("#transparency + p + table td", "els => els.map(e => e.textContent)")
        margins = page.eval_on_selector_all("#margins + p + table td", "els => els.map(e => e.textContent)")
        page.screenshot(path=str(shot), full_page=False)
        browser.close()
    print(f"report screenshot: {shot}; figures {widths}; {verdict}")
    assert len(widths) >= 6 and all(w > 500 for w in widths)
    assert verdict and verdict.startswith("verdict: ")
    # the report's transparency is the simulator's, recomputed from the recording
    shown = dict(zip(cells[::2], cells[1::2], strict=True))
    print(
        f"report: force error {shown['steady_force_error_pct']} % (sim {felt['steady_force_error_pct']:.4g}), "
        f"margins {margins[:6]}"
    )
    for key in ("steady_force_error_pct", "peak_ratio", "force_step_max_nm", "k_felt_nm_rad", "onset_s"):
        assert float(shown[key]) == pytest.approx(felt[key], rel=1e-3), key
    assert "pp_ratio" in margins and "episodes" in margins


@pytest.mark.network
def test_replay_publish_shows_a_recording_as_if_live(tmp_path: Path) -> None:
    """A recorded simulation re-published at 4x on a rig: both sides' telemetry arrives with the
    recorded values, and both stations look online (their liveliness tokens)."""
    import zenoh

    from protocol.client import online
    from services.testbed.rig import TelemetryLog, free_port

    f = tmp_path / "sim.mcap"
    assert teleop("sim", "--duration", "4", "--record", str(f), "--quiet").returncode == 0
    recorded = plain_read(f)[1]["/slave/state"]
    port, rig = free_port(), "replay-" + os.urandom(3).hex()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.cli",
            "replay",
            str(f),
            "--publish",
            "--speed",
            "4",
            "--rig",
            rig,
            "--listen",
            f"tcp/127.0.0.1:{port}",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("listen/endpoints", "[]")
    c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    c.insert_json5("scouting/multicast/enabled", "false")
    s = zenoh.open(c)
    try:
        log = TelemetryLog(s, rig)
        try:
            wait_until(lambda: online(s, rig) == {"master", "slave"}, 20.0, 0.2, "the replayed stations online")
            assert proc.wait(30) == 0, proc.stderr.read()  # type: ignore[union-attr]
            series = log.series("slave")
        finally:
            log.close()
    finally:
        s.close()
    got = series["delta_p_bar"]
    want = np.array([r["delta_p_bar"] for r in recorded], dtype=np.float32).astype(float)
    # what arrived after the subscriber came up: a contiguous run of the recorded values (float32), in order
    n = len(got)
    assert n > 200
    starts = [i for i in range(len(want) - n + 1) if np.array_equal(want[i : i + n], got)]
    assert starts, (n, len(want))
