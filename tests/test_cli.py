"""The `teleop` command as a user runs it: a real subprocess, its output parsed."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from bilateral import kernels


def teleop(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        [sys.executable, "-m", "services.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=Path(__file__).resolve().parents[1],
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"teleop {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


def test_sim_json_has_the_documented_fields() -> None:
    out = json.loads(
        teleop(
            "sim",
            "--scenario",
            "contact-soft",
            "--controller",
            "fntsmc",
            "--observer",
            "ndo",
            "--duration",
            "14",
            "--json",
            "--quiet",
        ).stdout
    )
    for key in ("scenario", "controller", "observer", "duration_s", "wall_s", "metrics"):
        assert key in out
    assert out["scenario"] == "contact-soft" and out["observer"] == "ndo" and out["duration_s"] == pytest.approx(14.0)
    m = out["metrics"]
    for key in (
        "l2_ms_deg",
        "emax_ms_deg",
        "l2_ds_deg",
        "emax_ds_deg",
        "l2_dm_deg",
        "emax_dm_deg",
        "transparency_rms_nm",
        "contact_episodes",
    ):
        assert isinstance(m[key], (int, float)), key
    assert set(m["observers"]) == {"afob", "ndo", "rtob"}
    for o in m["observers"].values():
        assert o["rmse_slave_nm"] >= 0 and o["rmse_master_nm"] >= 0
    assert m["contact_episodes"] == 1


def test_sim_human_output_and_delay(tmp_path: Path) -> None:
    proc = teleop("sim", "--scenario", "free-space", "--duration", "3", "--delay-ms", "40", "--out", str(tmp_path))
    assert "θm − θs" in proc.stdout and "AFOB (selected)" in proc.stdout and "40 ms" in proc.stdout
    csv = next(tmp_path.glob("*.csv"))
    header = csv.read_text().splitlines()[0].split(",")
    assert header[0] == "t_s" and "master_theta_deg" in header and "slave_tau_hat_nm" in header
    assert "slave_est_afob_nm" in header and "master_delta_p_bar" in header


def test_bad_config_file_gives_one_line_and_status_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[slave.gains.fntsmc]\nalpha = 1.5\n")
    proc = teleop("sim", "--config", str(bad), check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "teleop: error: slave.gains.fntsmc.alpha: 1.5 is out of range (allowed (0.5, 1))"
    ]
    proc = teleop("sim", "--config", str(tmp_path / "missing.toml"), check=False)
    assert proc.returncode == 2 and "cannot read" in proc.stderr
    proc = teleop("sim", "--scenario", "manual", check=False)
    assert proc.returncode == 2 and "duration" in proc.stderr


def test_experiment_paper_json_and_tables(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """`teleop experiment paper`, in this process: the paper's runs are computed once, and both the
    JSON (with --out's files) and the markdown tables are rendered from them by the command itself."""
    import services.cli
    from bilateral import experiment

    real, kept = experiment.run_paper, []

    def once(*args: object, **kw: object) -> object:  # the second command renders the same runs
        if not kept:
            kept.append(real(*args, **kw))  # type: ignore[arg-type]
        return kept[0]

    monkeypatch.setattr(experiment, "run_paper", once)
    assert services.cli.main(["experiment", "paper", "--json", "--out", str(tmp_path)]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert set(out["table3"]) == {"pid", "tsmc", "fntsmc"}
    assert out["table3"]["pid"]["paper"]["l2_ms_deg"] == 0.6496
    verdicts = {c["text"]: c["reproduced"] for c in out["claims"]}
    assert len(verdicts) >= 8
    # what this simulation shows (reference configuration): the ordering of Table 3 and one
    # contact episode hold; the absolute free-space figures do not come within a factor 2
    assert verdicts["Table 3 ordering PID > TSMC > FNTSMC+AFOB for θm−θs  L2[e]"] is True
    assert verdicts["contact-stiff: one contact from about 13 s to 19 s"] is True
    assert verdicts["FNTSMC+AFOB free-space errors within a factor 2 of Table 3"] is False
    fnt = out["table3"]["fntsmc"]
    assert fnt["simulated"]["l2_ms_deg"] < 0.4  # the slave tracks theta_m itself (0.29 deg measured)
    assert set(fnt["simulated_received_velocity"]) == set(fnt["simulated"])
    assert "done" in cap.err  # progress went to stderr, with the time so far and an estimate of the rest
    lines = [x for x in cap.err.splitlines() if x.startswith("[")]
    assert re.search(r"^\[1/8\] .* done · \d+ s, about \d+ s left$", lines[0]), lines
    assert re.search(r"^\[8/8\] .* done · \d+ s in all$", lines[-1]), lines
    assert len(list(tmp_path.glob("*.csv"))) == 8
    assert services.cli.main(["experiment", "paper", "--quiet"]) == 0
    md = capsys.readouterr().out
    assert "## Table 3" in md and "| PID sim | paper |" in md.replace("  ", " ")
    assert "- Table 3 ordering PID > TSMC > FNTSMC+AFOB for θm−θs  L2[e]: reproduced (" in md
    assert "- FNTSMC+AFOB free-space errors within a factor 2 of Table 3: **NOT reproduced** (" in md
    assert "from the received ω_m" in md
    assert len(kept) == 1


def test_experiment_paper_runs_compiled_and_prints_what_the_objects_print() -> None:
    """`teleop experiment paper` runs its eight runs as the compiled loop (where numba is installed;
    8 runs in 10.3 s as objects, 1.7 s compiled, on the VM this was chosen on): every table and claim
    it prints is the plain-Python run's, character for character, but for the line that says how long
    it took."""
    import os

    def paper(mode: str) -> list[str]:
        env = (
            {**os.environ, "TELEOP_KERNELS": mode}
            if mode
            else {k: v for k, v in os.environ.items() if k != "TELEOP_KERNELS"}
        )
        r = subprocess.run(
            [sys.executable, "-m", "services.cli", "experiment", "paper", "--quiet"],
            capture_output=True, text=True, timeout=600, env=env, cwd=Path(__file__).resolve().parents[1],
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        return r.stdout.splitlines()

    plain, default = paper("python"), paper("")
    assert re.match(r"^\(8 runs in [0-9.]+ s, as objects, plain Python\)$", plain[-1]), plain[-1]
    compiled = "the compiled loop" if kernels.available() else "as objects, plain Python"
    assert re.match(rf"^\(8 runs in [0-9.]+ s, {compiled}\)$", default[-1]), default[-1]
    assert plain[:-1] == default[:-1] and "## Table 3" in "\n".join(plain)
    print(plain[-1], "as objects;", default[-1], "by default")


def test_rtob_driving_a_controller_warns_in_one_line_and_runs() -> None:
    proc = teleop("sim", "--scenario", "contact-stiff", "--observer", "rtob", "--json", "--quiet")
    lines = [ln for ln in proc.stderr.splitlines() if "warning" in ln]
    assert len(lines) == 2 and all("RTOB" in ln and "unstable" in ln for ln in lines)  # master, slave
    assert lines[0].startswith("teleop sim: master: warning:")
    # it runs (not refused), and the warning is earned: the slave bounces off the wall
    assert json.loads(proc.stdout)["metrics"]["contact_episodes"] > 10
    quiet = teleop("sim", "--scenario", "free-space", "--duration", "1", "--observer", "ndo", "--quiet")
    assert "warning" not in quiet.stderr


def test_the_router_names_the_endpoint_it_listens_on() -> None:
    """Old code: its startup line said tcp/127.0.0.1:7446 whatever it listened on."""
    import subprocess
    import sys

    from services.testbed.rig import ROOT, free_port

    port = free_port()
    p = subprocess.Popen(
        [sys.executable, "-m", "services.cli", "router", "--listen", f"tcp/127.0.0.1:{port}"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = p.stderr.readline()  # type: ignore[union-attr]
    finally:
        p.terminate()  # at once, as it starts (a stop signal then once hung it: the test below)
        try:
            p.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()
            raise AssertionError("the router did not stop within 15 s of SIGTERM") from None
    assert p.returncode == 0, p.returncode
    assert f"listening on tcp/127.0.0.1:{port}" in line and "7446" not in line, line


def test_a_stop_signal_inside_the_events_own_wait_sets_it_and_returns() -> None:
    """Old code: every long-running command's SIGTERM/SIGINT handler called ``event.set()``, which takes
    the event's lock; a signal landing while the main thread held it (inside ``event.wait()``) hung the
    process for ever (a `teleop router` stopped just after it started, once in an idle suite run). The
    handler now returns at once, and the event is set as soon as the lock is free."""
    import signal
    import threading

    from services.signals import stop_on_signals

    stop = threading.Event()
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        stop_on_signals(stop)
        handler = signal.getsignal(signal.SIGTERM)
        assert callable(handler)
        returned = threading.Event()

        def inside_the_lock() -> None:
            with stop._cond:  # type: ignore[attr-defined]  # where Event.wait() is when the signal lands
                handler(signal.SIGTERM, None)
                returned.set()

        threading.Thread(target=inside_the_lock, daemon=True).start()
        assert returned.wait(5.0), "the handler waited for the lock its own thread holds"
        assert stop.wait(5.0)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
