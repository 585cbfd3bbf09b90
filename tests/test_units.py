"""The CLI's one rule for units, as a user meets it: durations need a unit, fractions a %, errors
speak the units typed, surprising-but-valid values warn. Parsers directly, then the real command."""

from __future__ import annotations

import json
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from bilateral.params import ConfigError
from services.testbed.rig import free_port
from services.units import delay_warnings, fix_negative_values, parse_duration_ms, parse_percent

ROOT = Path(__file__).resolve().parents[1]


def teleop(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=60
    )


@pytest.mark.parametrize(
    "text,ms", [("80ms", 80.0), ("0.08s", 80.0), ("0ms", 0.0), (" 2.5 ms", 2.5), ("1e2ms", 100.0), ("0", 0.0)]
)
def test_durations_with_units(text: str, ms: float) -> None:
    assert parse_duration_ms("m2s", text) == pytest.approx(ms, rel=1e-12)


@pytest.mark.parametrize(
    "text,message",
    [
        ("100", "m2s: '100' needs a unit: 100ms or 100s"),
        ("-5ms", "m2s: -5ms is negative; a delay is 0 ms or more"),
        ("fast", "m2s: 'fast' is not a duration like 80ms or 0.08s"),
        ("20s", "m2s: 20000 ms is out of range (allowed 0 to 10000 ms)"),
    ],
)
def test_duration_mistakes_are_named_in_milliseconds(text: str, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_duration_ms("m2s", text)
    assert str(err.value) == message


def test_fractions_are_percentages() -> None:
    assert parse_percent("loss", "1%") == pytest.approx(0.01)
    assert parse_percent("loss", "0.5 %") == pytest.approx(0.005)
    assert parse_percent("loss", "0") == 0.0  # zero needs no unit
    for text, message in (
        ("1", "loss: '1' needs a % sign: 1% (a fraction is written as a percentage)"),
        ("-3%", "loss: -3% is negative; allowed 0% to 100%"),
        ("150%", "loss: 150% is more than 100%"),
    ):
        with pytest.raises(ConfigError) as err:
            parse_percent("loss", text)
        assert str(err.value) == message


def test_surprising_values_warn() -> None:
    assert delay_warnings(80.0, 80.0, 5.0, 0.01) == []
    lines = delay_warnings(10.0, None, 20.0, None)
    assert len(lines) == 1 and "jitter 20 ms is larger than the m2s delay 10 ms" in lines[0]
    assert "more than 2 s" in delay_warnings(5000.0, None, None, None)[0]
    assert "loss 50%" in delay_warnings(None, None, None, 0.5)[0]


def test_negative_values_reach_their_parser() -> None:
    assert fix_negative_values(["delay", "set", "--m2s", "-5ms", "--rig", "x"], ("--m2s",)) == [
        "delay",
        "set",
        "--m2s=-5ms",
        "--rig",
        "x",
    ]
    assert fix_negative_values(["--m2s", "--s2m", "4ms"], ("--m2s",)) == ["--m2s", "--s2m", "4ms"]


@pytest.mark.parametrize(
    "args,line",
    [
        (["--m2s", "100"], "teleop: error: m2s: '100' needs a unit: 100ms or 100s"),
        (["--m2s", "-5ms"], "teleop: error: m2s: -5ms is negative; a delay is 0 ms or more"),
        (["--loss", "1"], "teleop: error: loss: '1' needs a % sign: 1% (a fraction is written as a percentage)"),
    ],
)
def test_delay_set_mistakes_give_one_line_before_connecting(args: list[str], line: str) -> None:
    proc = teleop(
        "delay", "set", *args, "--rig", "units-" + uuid.uuid4().hex[:6], "--connect", f"tcp/127.0.0.1:{free_port()}"
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [line]


@pytest.mark.parametrize(
    "args,line",
    [
        (["--delay-ms", "-5"], "teleop: error: delay-ms: -5 is negative; a delay is 0 ms or more"),
        (["--delay-ms", "20000"], "teleop: error: delay-ms: 20000 ms is out of range (allowed 0 to 10000 ms)"),
        (["--jitter", "20"], "teleop: error: jitter: '20' needs a unit: 20ms or 20s"),
        (["--loss", "10"], "teleop: error: loss: '10' needs a % sign: 10% (a fraction is written as a percentage)"),
    ],
)
def test_sim_mistakes_speak_the_units_typed(args: list[str], line: str) -> None:
    proc = teleop("sim", "--scenario", "free-space", "--duration", "0.1", *args)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [line]


def test_sim_warns_of_surprising_network_settings_and_runs() -> None:
    proc = teleop(
        "sim", "--scenario", "free-space", "--duration", "0.2", "--jitter", "20ms", "--loss", "30%", "--quiet", "--json"
    )
    assert proc.returncode == 0 and json.loads(proc.stdout)["metrics"]
    warnings = [ln for ln in proc.stderr.splitlines() if ln.startswith("teleop sim: warning:")]
    assert len(warnings) == 3, proc.stderr  # jitter above each direction's delay (0 ms), and the loss
    assert "jitter 20 ms is larger than the m2s delay 0 ms" in warnings[0]
    assert "loss 30% drops more than one sample in five" in warnings[2]


@pytest.mark.parametrize(
    "args,line",
    [
        (
            ["master", "--link-timeout-ms", "-5"],
            "teleop: error: link-timeout-ms: -5 ms is out of range (allowed 1 to 60000 ms)",
        ),
        (["slave", "--rate-hz", "5000"], "teleop: error: rate-hz: 5000 Hz is out of range (allowed 1 to 1000 Hz)"),
        (
            ["slave", "--spin-us", "-1"],
            "teleop: error: spin-us: -1 us is out of range (allowed 0 to 2500 us: half the period)",
        ),
        (
            ["master", "--rate-hz", "1000", "--spin-us", "nan"],
            "teleop: error: spin-us: nan us is out of range (allowed 0 to 500 us: half the period)",
        ),
        (["demo", "--rate-hz", "0.5"], "teleop: error: rate-hz: 0.5 Hz is out of range (allowed 1 to 1000 Hz)"),
        (
            ["demo", "--duration", "-1"],
            "teleop: error: duration: -1 s: the demo's duration is more than 0 s (or leave it out)",
        ),
        (
            ["coupling", "set", "wave", "--b", "1"],
            "teleop: error: coupling.wave.b_nms_rad: 1.0 is out of range (allowed [2, 10])",
        ),
    ],
)
def test_station_demo_and_coupling_mistakes_are_one_line_before_starting(args: list[str], line: str) -> None:
    proc = teleop(*args, "--rig", "units-" + uuid.uuid4().hex[:6])
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [line]


@pytest.mark.parametrize("jobs", ["-1", "1025"])
def test_a_study_asked_for_impossible_workers_is_one_line_before_starting_any(jobs: str) -> None:
    """``--jobs`` below 0 or above 1024 (a typo of 10 000 would fork the machine to a halt): refused
    before a worker starts, naming the range, for the map, the Z-width and a sweep alike."""
    line = f"teleop: error: jobs: {jobs} is out of range (allowed 0 to 1024; 0: one per core)"
    for which in ("delay", "zwidth", "sweep"):
        proc = teleop("experiment", which, "--quick", "--jobs", jobs)
        assert proc.returncode == 2 and proc.stderr.strip().splitlines() == [line], proc.stderr


def test_help_shows_percent_once() -> None:
    out = teleop("delay", "--help").stdout
    assert "1%" in out and "1%%" not in out and "80ms" in out


def test_gains_set_without_a_value_says_so() -> None:
    proc = teleop("gains", "set", "--side", "slave", "lambda", "--connect", f"tcp/127.0.0.1:{free_port()}")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "teleop: error: gains: 'lambda' needs a value: name=value, like lambda=8"
    ]


def test_scenario_start_needs_a_name() -> None:
    proc = teleop("scenario", "start", "--connect", f"tcp/127.0.0.1:{free_port()}")
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("teleop: error: scenario: start needs a name: one of free-space, ")


@pytest.mark.network
def test_status_json_offline_has_every_documented_key() -> None:
    from services.cli.status import STATUS_KEYS

    # a tool that listens nowhere and dials a free port: no station is there
    proc = teleop(
        "status", "--json", "--rig", "units-" + uuid.uuid4().hex[:6], "--connect", f"tcp/127.0.0.1:{free_port()}"
    )
    assert proc.returncode == 1 and "nothing answered at" in proc.stderr, proc.stderr  # offline: exit 1, says why
    snap = json.loads(proc.stdout)
    for side in ("master", "slave"):
        assert set(STATUS_KEYS) <= set(snap[side]), side
        assert snap[side]["online"] is False
        assert all(snap[side][k] is None for k in STATUS_KEYS if k not in ("online", "link", "disagreements"))
        assert snap[side]["disagreements"] == []  # nothing to compare with
    for key in ("rate_hz", "period_error_p99_s", "sample_drops", "link_trips", "scenario_remaining_s", "recording"):
        assert key in STATUS_KEYS


def test_the_readme_documents_every_status_key_and_no_other() -> None:
    """The README's table, not the code compared with itself (it lacked ``recording`` once)."""
    import re

    from protocol.status import KEYS

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text[text.index("### `teleop status --json`") : text.index("### Control requests")]
    documented = re.findall(r"^\| `([a-z0-9_]+)` \|", section, flags=re.M)
    assert sorted(documented) == sorted(KEYS)


def test_flags_that_name_their_unit_take_a_bare_number_or_any_duration() -> None:
    """`sim --delay-ms 100ms` and `--duration 10s` were "invalid float value" though the metavar said
    DURATION: a flag that names its unit takes a number in it, or any duration with its unit."""
    import argparse

    from services.units import duration_in

    ms, s = duration_in("ms"), duration_in("s")
    assert ms("100") == 100.0 and ms("100ms") == 100.0 and ms("0.1s") == pytest.approx(100.0)
    assert s("10") == 10.0 and s("10s") == 10.0 and s("500ms") == pytest.approx(0.5)
    with pytest.raises(argparse.ArgumentTypeError, match="not a duration"):
        s("10x")
    r = subprocess.run(
        [sys.executable, "-m", "services.cli", "sim", "--scenario", "free-space", "--duration", "100ms",
         "--delay-ms", "0.02s", "--json"],
        cwd=ROOT, capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["duration_s"] == pytest.approx(0.1) and out["delay_s"]["m2s_s"] == pytest.approx(0.02)


def test_a_loss_written_as_a_fraction_is_told_its_percentage() -> None:
    from services.units import parse_percent

    with pytest.raises(ConfigError, match=r"0\.01%; 1% if 0\.01 was a fraction"):
        parse_percent("loss", "0.01")


def test_every_teleop_line_of_the_readme_parses_as_pasted() -> None:
    """Old README: the two-host block put host A's and host B's commands side by side, and pasting
    it gave `unrecognized arguments: teleop slave`. Every `teleop ...` line of a shell block parses."""
    import re
    import shlex

    from services.cli import VALUE_OPTIONS, build_parser

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    parser = build_parser()
    seen = 0
    for block in re.findall(r"```sh\n(.*?)```", text, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.split(r"\s#\s", line)[0].strip()
            if not line.startswith("teleop "):
                continue
            argv = fix_negative_values(shlex.split(line)[1:], VALUE_OPTIONS)
            try:
                args, extra = parser.parse_known_args(argv)
            except SystemExit:
                raise AssertionError(f"the README's line does not parse: {line}") from None
            assert not extra or args.command == "gains", f"{line}: unrecognized {extra}"
            seen += 1
    assert seen >= 10, seen


def test_the_stall_watch_sees_a_stop_of_its_process() -> None:
    """The suite's account of a machine that stopped (services/testbed/stalls.py): its process,
    stopped for 150 ms, reports a late wake-up of about that length, which counts as one stop that
    can trip a link; one of 30 ms is reported and does not count."""
    import os
    import signal
    import time

    from services.testbed.stalls import StallWatch

    watch = StallWatch()

    def stopped(seconds: float) -> tuple[float, list[tuple[float, float]], int]:
        """Stop the watch's process for ``seconds``: when, what it reported, how many link stops."""
        t = time.monotonic() - 0.01
        os.kill(watch.pid, signal.SIGSTOP)
        time.sleep(seconds)
        os.kill(watch.pid, signal.SIGCONT)
        deadline = time.monotonic() + 5.0
        while not watch.between(t, time.monotonic()) and time.monotonic() < deadline:
            time.sleep(0.01)
        now = time.monotonic()
        return t, watch.between(t, now), watch.link_stops(t, now)

    try:
        time.sleep(1.0)  # started, and running
        t0, seen, long_stops = stopped(0.15)
        time.sleep(0.5)
        t1, short, short_link_stops = stopped(0.03)
    finally:
        watch.close()
    assert len(seen) == 1 and 0.14 <= seen[0][1] <= 1.0, seen
    assert long_stops == 1
    line = watch.describe(t0, t1)
    assert line.startswith("the machine stopped 1 time(s) for more than 20 ms") and "longest" in line, line
    # (a busy machine may wake it later than the 30 ms; the count is judged against what it saw)
    assert len(short) == 1 and short_link_stops == (1 if short[0][1] >= 0.05 else 0), short
