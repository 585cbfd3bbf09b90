"""examples/client.py, the independent client written from docs/protocol.md, against real stations."""

from __future__ import annotations

import ast
import subprocess
import sys

import pytest

from protocol.client import ask
from services.testbed.rig import ROOT, running_rig

pytestmark = [pytest.mark.network]

CLIENT = ROOT / "examples" / "client.py"


def test_client_imports_nothing_of_the_project() -> None:
    tree = ast.parse(CLIENT.read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert names <= {"argparse", "struct", "time", "msgpack", "zenoh"}, names
    assert len(CLIENT.read_text().splitlines()) <= 70


def test_client_prints_live_angles_and_sets_a_gain() -> None:
    with running_rig() as (rig, s):
        connect = [
            a for pair in (("--connect", rig.endpoint("master")), ("--connect", rig.endpoint("slave"))) for a in pair
        ]
        proc = subprocess.run(
            [sys.executable, str(CLIENT), *connect, "--rig", rig.name, "--seconds", "2", "--set", "slave", "lambda=7"],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
        )
        assert proc.returncode == 0, proc.stderr
        lines = proc.stdout.splitlines()
        angles = [ln for ln in lines if ln.startswith("angles [deg]: ")]
        assert len(angles) == 2 and "master " in angles[-1] and "slave " in angles[-1], lines
        assert lines[-1].startswith("slave: ok "), lines
        fields = {f["name"]: f["value"] for f in ask(s, rig.name, "slave", "gains.show").data["fields"]}
        assert fields["lambda"] == 7.0
        bad = subprocess.run(
            [sys.executable, str(CLIENT), *connect, "--rig", rig.name, "--seconds", "0", "--set", "slave", "lambda=-5"],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
        )
        assert bad.stdout.splitlines()[-1].startswith("slave: rejected: lambda: -5.0 is out of range"), bad.stdout
