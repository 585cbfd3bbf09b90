"""The secure setup of deploy/secure/: TLS on every link, passwords, and access control.

Real router and stations on loopback, with certificates made by deploy/make-certs.sh (needs openssl;
skips saying so without it).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from protocol import keys
from protocol.client import ask, online
from protocol.messages import Reply, Request
from services.demo import stop_all
from services.testbed.rig import ROOT, TelemetryLog, free_port, wait_until
from services.testbed.secure import make_certs, password, setup_dir

pytestmark = [
    pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is needed to make certificates"),
    pytest.mark.network,
]
RIG = "secure"


def session(tmp: Path, who: str, port: int) -> zenoh.Session:
    conf = zenoh.Config.from_file(str(tmp / f"{who}.json5"))
    conf.insert_json5("connect/endpoints", f'["tls/localhost:{port}"]')
    return zenoh.open(conf)


class Secure:
    def __init__(self, tmp: Path) -> None:
        self.tmp = setup_dir(tmp)
        self.port = free_port()
        self.procs: list[subprocess.Popen[str]] = []

    def start(self, *args: str) -> subprocess.Popen[str]:
        p = subprocess.Popen(
            [sys.executable, "-m", "services.cli", *args],
            cwd=self.tmp,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.procs.append(p)
        return p

    def station(self, side: str) -> subprocess.Popen[str]:
        return self.start(
            side,
            "--rig",
            RIG,
            "--zenoh-config",
            str(self.tmp / f"{side}.json5"),
            "--connect",
            f"tls/localhost:{self.port}",
        )

    def teleop(self, who: str, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [
                sys.executable,
                "-m",
                "services.cli",
                *args,
                "--rig",
                RIG,
                "--zenoh-config",
                str(self.tmp / f"{who}.json5"),
                "--connect",
                f"tls/localhost:{self.port}",
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=timeout,
        )

    def close(self) -> None:
        stop_all(self.procs)  # type: ignore[arg-type]


def _listening(port: int) -> bool:
    """Something accepts TCP connections on localhost:``port``."""
    import socket

    try:
        with socket.create_connection(("localhost", port), timeout=0.5):
            return True
    except OSError:
        return False


@pytest.fixture(scope="module")
def secure(tmp_path_factory):  # type: ignore[no-untyped-def]
    s = Secure(tmp_path_factory.mktemp("secure"))
    try:
        s.start("router", "--zenoh-config", str(s.tmp / "router.json5"), "--listen", f"tls/localhost:{s.port}")
        wait_until(lambda: _listening(s.port), 30.0, 0.05, "the router listening")  # clients give up at once
        s.station("master")
        s.station("slave")
        cli = session(s.tmp, "cli", s.port)
        try:
            wait_until(lambda: online(cli, RIG) == {"master", "slave"}, 40.0, 0.3, "both stations online over TLS")
            wait_until(
                lambda: all(ask(cli, RIG, x, "status").data.get("link") == "ok" for x in ("master", "slave")),
                20.0,
                0.2,
                "both links ok over TLS",
            )
            yield s, cli
        finally:
            cli.close()
    finally:
        s.close()


def test_stations_run_over_tls_with_passwords(secure) -> None:  # type: ignore[no-untyped-def]
    s, cli = secure
    proc = s.teleop("cli", "status", "--json")
    assert proc.returncode == 0, proc.stderr
    assert '"link": "ok"' in proc.stdout
    assert ask(cli, RIG, "slave", "gains.set", {"values": {"rho1": 11.0}}).ok  # an operator may steer
    assert ask(cli, RIG, "slave", "gains.set", {"values": {"rho1": 10.0}}).ok
    st = ask(cli, RIG, "master", "status").data
    assert st["rtt_s"] is not None and st["rtt_s"] > 0


def test_observer_reads_telemetry_but_cannot_steer(secure) -> None:  # type: ignore[no-untyped-def]
    s, cli = secure
    before = {x: ask(cli, RIG, x, "status").data for x in ("master", "slave")}
    gains = ask(cli, RIG, "slave", "gains.show").data
    obs = session(s.tmp, "observer", s.port)
    try:
        log = TelemetryLog(obs, RIG)
        time.sleep(1.5)
        log.close()
        assert log.batches["master"] and log.batches["slave"]  # telemetry is readable
        assert online(obs, RIG) == {"master", "slave"}
        r = ask(obs, RIG, "slave", "gains.set", {"values": {"lambda": 3.0}}, timeout_s=1.5)
        # the router denies the query, so Zenoh answers at once that nothing serves the key
        assert not r.ok and ("no station answers" in r.error or "no reply" in r.error), r.error
        r = ask(obs, RIG, "master", "delay.set", {"m2s_s": 0.5}, timeout_s=1.5)
        assert not r.ok
        pub = obs.declare_publisher(keys.samples(RIG, "m2s"))
        for _ in range(200):
            pub.put(b"\x93garbage")
        pub.undeclare()
        time.sleep(1.0)
    finally:
        obs.close()
    after = {x: ask(cli, RIG, x, "status").data for x in ("master", "slave")}
    assert ask(cli, RIG, "slave", "gains.show").data == gains
    assert after["master"]["delay_s"] == before["master"]["delay_s"]
    assert after["slave"]["sample_drops"] == before["slave"]["sample_drops"]  # the puts never arrived
    assert after["slave"]["link"] == "ok"


def _refused(proc: subprocess.CompletedProcess[str]) -> str:
    assert proc.returncode != 0
    lines = [x for x in proc.stderr.strip().splitlines() if x.strip()]
    assert len(lines) == 1, proc.stderr
    return lines[0]


def test_wrong_password_is_refused_with_one_line(secure) -> None:  # type: ignore[no-untyped-def]
    s, _ = secure
    bad = s.tmp / "cli-badpw.json5"
    bad.write_text((s.tmp / "cli.json5").read_text().replace(password(s.tmp, "cli"), "wrong-password"))
    # it gives up on its own and does not hang: a hang raises TimeoutExpired (a generous bound, not a timing)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.cli",
            "status",
            "--rig",
            RIG,
            "--zenoh-config",
            str(bad),
            "--connect",
            f"tls/localhost:{s.port}",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    line = _refused(proc)
    assert "cannot open the Zenoh session" in line and "user/password" in line and "'cli'" in line


def test_certificate_from_another_ca_is_refused(secure, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    s, _ = secure
    make_certs(tmp_path / "other")
    bad = s.tmp / "cli-otherca.json5"
    text = (s.tmp / "cli.json5").read_text()
    text = text.replace(f"{s.tmp}/certs/cli.pem", f"{tmp_path}/other/cli.pem")
    text = text.replace(f"{s.tmp}/certs/cli.key", f"{tmp_path}/other/cli.key")
    bad.write_text(text)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.cli",
            "status",
            "--rig",
            RIG,
            "--zenoh-config",
            str(bad),
            "--connect",
            f"tls/localhost:{s.port}",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    line = _refused(proc)
    assert "TLS" in line and "this process's certificate was refused" in line


def test_unreachable_endpoint_fails_fast(tmp_path: Path) -> None:
    s = Secure(tmp_path)
    proc = s.teleop("cli", "status")  # nothing listens on that port
    line = _refused(proc)
    assert "cannot open the Zenoh session" in line and "not reachable" in line


#: What each identity may do on each key of a rig (everything else must be refused by the router).
MAY = {
    "master": {
        ("put", "m2s"),
        ("put", "telemetry/master"),
        ("serve", "ctl/master"),
        ("announce", "alive/master"),
        ("put", "events/master"),
        ("serve", "info/master"),
    },
    "slave": {
        ("put", "s2m"),
        ("put", "telemetry/slave"),
        ("serve", "ctl/slave"),
        ("announce", "alive/slave"),
        ("put", "events/slave"),
        ("serve", "info/slave"),
    },
    "cli": set(),
    "observer": set(),
    "recorder": set(),
}
KEYS = (
    "m2s",
    "s2m",
    "telemetry/master",
    "telemetry/slave",
    "ctl/master",
    "ctl/slave",
    "alive/master",
    "alive/slave",
    "events/master",
    "events/slave",
    "info/master",
    "info/slave",
)


def test_every_identity_may_publish_serve_and_announce_only_its_own_side(secure) -> None:  # type: ignore[no-untyped-def]
    """Each identity tries every operation on every key, on a rig of its own; allowed receivers
    (observer for telemetry and liveliness, the other station's identity for control samples, the
    cli for queries) see exactly what the policy allows, nothing of an impersonation."""
    s, cli = secure
    verifiers = {who: session(s.tmp, who, s.port) for who in ("observer", "master", "slave")}
    seen: dict[tuple[str, str, str], bool] = {}
    try:
        for who in MAY:
            rig = f"acl-{who}"
            got: dict[str, list[bytes]] = {k: [] for k in KEYS}

            def note(smp: zenoh.Sample, got: dict[str, list[bytes]] = got) -> None:
                got[str(smp.key_expr).split("/", 2)[2]].append(b"x")

            subs = [
                verifiers["observer"].declare_subscriber(f"teleop/{rig}/telemetry/*", note),
                verifiers["observer"].declare_subscriber(f"teleop/{rig}/events/*", note),
                verifiers["slave"].declare_subscriber(f"teleop/{rig}/m2s", note),
                verifiers["master"].declare_subscriber(f"teleop/{rig}/s2m", note),
            ]
            rogue = session(s.tmp, who, s.port)
            try:
                fake = Reply(True, data={"rogue": True}).encode()
                qbls = [
                    rogue.declare_queryable(f"teleop/{rig}/{k}", lambda q, fake=fake: q.reply(q.key_expr, fake))
                    for k in KEYS
                    if k.startswith(("ctl/", "info/"))
                ]
                tokens = [rogue.liveliness().declare_token(f"teleop/{rig}/{k}") for k in KEYS if k.startswith("alive/")]
                time.sleep(1.0)  # declarations propagate through the router (or are refused there)
                for _ in range(10):
                    for k in KEYS:
                        if not k.startswith(("ctl/", "info/", "alive/")):
                            rogue.put(f"teleop/{rig}/{k}", b"\x90")
                    time.sleep(0.05)
                time.sleep(0.5)
                for k in KEYS:
                    if k.startswith(("ctl/", "info/")):
                        replies = list(cli.get(f"teleop/{rig}/{k}", payload=Request("status").encode(), timeout=1.0))
                        seen[(who, "serve", k)] = any(r.ok is not None for r in replies)
                    elif k.startswith("alive/"):
                        alive = list(verifiers["observer"].liveliness().get(f"teleop/{rig}/{k}", timeout=1.0))
                        seen[(who, "announce", k)] = any(r.ok is not None for r in alive)
                    else:
                        seen[(who, "put", k)] = bool(got[k])
                for h in (*qbls, *tokens):
                    h.undeclare()
            finally:
                rogue.close()
                for sub in subs:
                    sub.undeclare()
    finally:
        for v in verifiers.values():
            v.close()
    allowed = {(who, op, k) for who, pairs in MAY.items() for op, k in pairs}
    wrong = {case: did for case, did in seen.items() if did != (case in allowed)}
    assert len(seen) == len(MAY) * len(KEYS) and wrong == {}, wrong


def test_observers_recorder_and_stations_read_status_but_may_not_change_it(secure) -> None:  # type: ignore[no-untyped-def]
    """Old code: the observer identity could not read status (one key served reads and changes).
    Read-only requests have their own key; a change sent there is refused by the station too. The
    stations' identities read status as well (a starting station asks its peer: the duplicate guard)."""
    s, cli = secure
    for who in ("observer", "recorder", "master", "slave"):
        sess = session(s.tmp, who, s.port)
        try:
            st = ask(sess, RIG, "slave", "status")
            assert st.ok and st.data["link"] == "ok", st.error
            assert ask(sess, RIG, "master", "gains.show").ok
            lam = ask(cli, RIG, "slave", "gains.show").data
            for key in (keys.control(RIG, "slave"), keys.info(RIG, "slave")):
                replies = list(
                    sess.get(key, payload=Request("gains.set", {"values": {"lambda": 3.0}}).encode(), timeout=1.5)
                )
                answers = [Reply.decode(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
                # ctl: denied by the router (no answer); info: the station says it only reads
                assert all(not a.ok and "read-only" in a.error for a in answers), answers
            assert ask(cli, RIG, "slave", "gains.show").data == lam
        finally:
            sess.close()


def test_the_recorder_identity_records_everything_it_needs(secure, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """Old code: in the secure setup `teleop record` silently recorded no events, requests or samples."""
    s, cli = secure
    done: dict[str, subprocess.CompletedProcess[str]] = {}
    rec = threading.Thread(
        target=lambda: done.setdefault(
            "p", s.teleop("recorder", "record", "--out", str(tmp_path), "--duration", "5", timeout=90)
        )
    )
    rec.start()
    time.sleep(2.5)
    # requests (and their events) until the recording ends: at load 8 the recorder subscribed after
    # one pair sent 2.5 s in had passed, and recorded no events
    while rec.is_alive():
        assert ask(cli, RIG, "slave", "gains.set", {"values": {"rho1": 10.5}}).ok
        assert ask(cli, RIG, "slave", "gains.set", {"values": {"rho1": 10.0}}).ok
        rec.join(0.5)
    rec.join(90)
    proc = done["p"]
    assert proc.returncode == 0, proc.stderr
    print(proc.stdout.strip().splitlines()[-1])
    assert "no " not in proc.stderr, proc.stderr  # nothing it expected was missing
    from services.recording import load

    (path,) = tmp_path.glob("*.mcap")
    msgs = load(path)
    for topic in ("/master/state", "/slave/state", "/master/sent", "/slave/sent", "/events", "/requests"):
        assert msgs.get(topic), (topic, sorted(msgs))
    assert any(r["op"] == "gains.set" and r["ok"] for r in msgs["/requests"])
    assert all("error" not in c for c in msgs["/config"][0]["config"].values())  # both configurations read


def test_no_client_certificate_can_play_the_router(secure, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """Old code: every leaf had server-authentication usage and the router's names: a stock Zenoh
    router holding the observer's certificate was accepted by an unmodified master.json5."""
    s, _ = secure
    fake = s.tmp / "router-with-observer-cert.json5"
    fake.write_text((s.tmp / "router.json5").read_text().replace("certs/router.", "certs/observer."))
    port = free_port()
    router = s.start("router", "--zenoh-config", str(fake), "--listen", f"tls/localhost:{port}")
    try:
        time.sleep(1.5)
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "services.cli",
                "status",
                "--rig",
                RIG,
                "--zenoh-config",
                str(s.tmp / "master.json5"),
                "--connect",
                f"tls/localhost:{port}",
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        line = _refused(proc)
        print(line)
        assert "TLS" in line and "certificate was refused" in line
    finally:
        router.terminate()
        router.communicate(timeout=15)


@pytest.mark.parametrize("password", ["@PASSWORD@", "change-me-master"])
def test_a_shipped_password_is_refused_before_anything_starts(secure, tmp_path: Path, password: str) -> None:  # type: ignore[no-untyped-def]
    s, _ = secure
    cfg = tmp_path / "master.json5"
    cfg.write_text(
        (s.tmp / "master.json5")
        .read_text()
        .replace(
            next(ln for ln in (s.tmp / "credentials.txt").read_text().splitlines() if ln.startswith("master:"))[7:],
            password,
        )
    )
    proc = subprocess.run(
        [sys.executable, "-m", "services.cli", "master", "--rig", "pw", "--zenoh-config", str(cfg)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    line = _refused(proc)
    assert "shipped default password" in line and "make-secure.sh" in line


def test_a_second_master_is_refused_in_the_secure_setup_too(secure) -> None:  # type: ignore[no-untyped-def]
    """Old code: the station identities could neither watch liveliness nor read their peer's status, so
    the guard against two masters of one rig found no live rig and a second master ran beside the first."""
    s, cli = secure
    p = s.station("master")
    try:
        _, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()
        _, err = p.communicate()
        raise AssertionError(f"a second master kept running in the secure setup: {err[-800:]}") from None
    print(err.strip())
    assert p.returncode == 3, err
    assert f"a master of rig {RIG!r} is already running and reachable" in err and "Traceback" not in err
    assert ask(cli, RIG, "slave", "status").data["link"] == "ok"  # the first pair runs on
