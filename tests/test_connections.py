"""Connections say what is wrong (issue 21): a malformed endpoint or rig name is one line with the
corrected form, `teleop status` names the endpoint that did not answer or the rigs that do, and exits
non-zero while a station is offline."""

from __future__ import annotations

import subprocess
import sys

import pytest

from services.testbed.rig import ROOT, free_port, running_rig


def teleop(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.parametrize(
    ("args", "fixed"),
    [
        (["status", "--connect", "127.0.0.1:7601"], "tcp/127.0.0.1:7601"),  # refused before any connection
        (["master", "--listen", "0.0.0.0:7520"], "tcp/0.0.0.0:7520"),
        (["slave", "--connect", "udp:/10.0.0.2:7447"], "<protocol>/<host>:<port>"),
        (["gains", "show", "--connect", ""], "<protocol>/<host>:<port>"),
    ],
)
def test_an_endpoint_without_its_protocol_is_one_line_with_the_corrected_form(args: list[str], fixed: str) -> None:
    r = teleop(*args)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "is not an endpoint" in lines[0] and fixed in lines[0], r.stderr


def test_a_bad_rig_name_says_what_a_name_may_hold() -> None:
    r = teleop("status", "--rig", "bad rig")
    assert r.returncode == 2 and "check_rig" not in r.stderr, r.stderr
    assert "rig name 'bad rig' must be 1-64 letters, digits, '_' or '-'" in r.stderr


def test_status_names_the_endpoint_that_did_not_answer() -> None:
    port = free_port()  # nothing listens there
    r = teleop("status", "--rig", "nobody-here", "--connect", f"tcp/127.0.0.1:{port}")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "OFFLINE" in r.stdout and f"nothing answered at tcp/127.0.0.1:{port}" in r.stderr, r.stderr


@pytest.mark.network
def test_status_of_a_wrong_rig_names_the_rigs_that_answer() -> None:
    with running_rig() as (rig, _):
        endpoints = rig.tool_args()[2:]
        r = teleop("status", "--rig", "not-" + rig.name, *endpoints)
        assert r.returncode == 1, r.stdout + r.stderr
        assert f"no station of rig 'not-{rig.name}' is online" in r.stderr and rig.name in r.stderr, r.stderr
        ok = teleop("status", *rig.tool_args())
        assert ok.returncode == 0 and "OFFLINE" not in ok.stdout, ok.stdout + ok.stderr
