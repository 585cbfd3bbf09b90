"""Arming on real stations over Zenoh: they start disarmed, `teleop arm` aligns and couples them,
`teleop disarm` uncouples them, a restarted peer must be armed again; each change is one event and
one line."""

from __future__ import annotations

import math
import time

import pytest

from protocol.client import ask
from services.testbed.rig import Rig, free_port, running_rig, teleop, wait_until

pytestmark = [pytest.mark.network]


def arming(s: object, rig: str) -> dict[str, tuple[str, str]]:
    out = {}
    for side in ("master", "slave"):
        d = ask(s, rig, side, "status").data
        out[side] = (d.get("arming"), d.get("arming_why"))
    return out


def test_stations_start_disarmed_and_teleop_arm_aligns_then_couples_them() -> None:
    with running_rig(arm=False) as (r, s):
        st = arming(s, r.name)
        assert st == {"master": ("disarmed", "started disarmed"), "slave": ("disarmed", "started disarmed")}, st
        assert ask(s, r.name, "master", "hand", {"angle_deg": 15.0}).ok  # the operator moves the master
        time.sleep(3.0)
        m, sl = (ask(s, r.name, x, "status").data for x in ("master", "slave"))
        print(f"disarmed: master {math.degrees(m['theta_rad']):.2f} deg, slave {math.degrees(sl['theta_rad']):.2f} deg")
        assert math.degrees(m["theta_rad"]) > 5.0 and abs(math.degrees(sl["theta_rad"])) < 0.5
        assert m["fade"] == 0.0  # no force shown to the operator
        a = teleop("arm", *r.tool_args())
        print(a.stdout.strip(), a.stderr.strip())
        assert a.returncode == 0 and a.stdout.startswith("armed in "), a.stdout + a.stderr
        m, sl = (ask(s, r.name, x, "status").data for x in ("master", "slave"))
        assert m["arming"] == sl["arming"] == "armed"
        assert abs(math.degrees(m["theta_rad"] - sl["theta_rad"])) < 2.5
        wait_until(lambda: ask(s, r.name, "master", "status").data["fade"] == 1.0, 5.0, 0.1, "the force faded in")
        d = teleop("disarm", *r.tool_args())
        assert d.returncode == 0, d.stderr
        assert "master: disarmed (disarm requested (teleop disarm))" in d.stdout, d.stdout
        wait_until(lambda: {v[0] for v in arming(s, r.name).values()} == {"disarmed"}, 5.0, 0.1, "both disarmed")


def test_arm_is_refused_without_a_peer_and_a_restarted_peer_must_be_armed_again() -> None:
    with running_rig() as (r, s):
        r.procs["slave"].terminate()
        _, slave_err = r.procs["slave"].communicate(timeout=15)
        wait_until(lambda: ask(s, r.name, "master", "status").data.get("link") == "lost", 10.0, 0.1, "link lost")
        a = teleop("arm", *r.tool_args())
        assert a.returncode == 1, a.stdout
        assert a.stderr.startswith("not armed: slave: "), a.stderr
        r.start("slave")
        wait_until(lambda: ask(s, r.name, "slave", "status").data.get("link") == "ok", 30.0, 0.2, "slave back")
        wait_until(
            lambda: arming(s, r.name)["master"] == ("disarmed", "the slave is disarmed"),
            10.0,
            0.1,
            "the master disarmed by the restarted slave",
        )
        a = teleop("arm", *r.tool_args())
        assert a.returncode == 0, a.stderr
    assert "armed: the arms are coupled" in slave_err and "teleop slave: stopped" in slave_err, slave_err


def test_a_station_alone_refuses_to_arm_and_says_why() -> None:
    rig = Rig()
    s = rig.session()
    try:
        rig.start("master")
        wait_until(lambda: ask(s, rig.name, "master", "status").ok, 30.0, 0.2, "master up")
        r = ask(s, rig.name, "master", "arm")
        assert not r.ok and r.error == "no fresh samples from the slave: nothing to align to; nothing changed"
        assert ask(s, rig.name, "master", "status").data["arming"] == "disarmed"
    finally:
        s.close()
        rig.stop_all()


def test_arming_auto_couples_from_the_start() -> None:
    with running_rig("--arming", "auto", arm=False) as (r, s):
        st = arming(s, r.name)
        assert st["master"][0] == st["slave"][0] == "armed", st
        rep = ask(s, r.name, "master", "arm")
        assert not rep.ok and "arming is auto" in rep.error


def test_a_second_master_of_a_live_rig_is_refused_with_one_line() -> None:
    """Old code: `teleop master` beside a running one, given another --listen port, made two masters on
    one rig (status showed one of them, with no warning)."""
    with running_rig(arm=False) as (r, s):
        p = teleop(
            "master",
            "--rig",
            r.name,
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
            "--connect",
            r.endpoint("slave"),
            timeout=60,
        )
        print(p.stderr.strip())
        assert p.returncode == 3, p.stderr
        assert f"a master of rig {r.name!r} is already running and reachable" in p.stderr
        assert "Traceback" not in p.stderr
        assert ask(s, r.name, "slave", "status").data["link"] == "ok"  # the first pair runs on
