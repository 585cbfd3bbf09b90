"""Two hosts on one machine: master and slave (and a router) in their own network namespaces.

Skips, printing why, where namespaces cannot be made (not root, no iproute2).
"""

from __future__ import annotations

import json
import time

import pytest

from services.testbed.netns import Hosts, why_not
from services.testbed.stalls import StallWatch

REASON = why_not()
pytestmark = [
    pytest.mark.skipif(REASON is not None, reason=f"multi-host tests: {REASON}"),
    pytest.mark.network,
    pytest.mark.root,
]


def probe(h: Hosts, machine: StallWatch, host: str, *zenoh_args: str, seconds: float = 5.0) -> dict:  # type: ignore[type-arg]
    t0 = time.monotonic()
    r = h.run(host, ["-m", "services.testbed.probe", "--seconds", str(seconds), *zenoh_args])
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    # (namespaces share the machine and its clock: the watch sees their stops too)
    out["machine_stops"] = machine.trips_allowed(t0, host)
    print(
        f"{host}: L2 θm−θs {out['l2_ms_deg']:.3f} deg, θd−θs {out['l2_ds_deg']:.3f} deg, "
        f"RTT p50 {out['rtt_ms_p50']:.2f} ms, p99 {out['rtt_ms_p99']:.2f} ms"
    )
    return out


def check(out: dict) -> None:  # type: ignore[type-arg]
    for side in ("master", "slave"):
        st, win = out["status"][side], out["window"][side]
        assert st["link"] == "ok" and out["link_trips"][side] <= out["machine_stops"], (side, st)
        drops = dict(st["sample_drops"])  # since the station started
        drops.pop("stale", 0)  # a backlog arrived over 100 ms later than the best path: dropped by design
        # a start on a loaded host: the first samples came slow, the offset was learnt from them, and the
        # first one over the normal path looks stamped in the future; the next re-learns (one sample)
        early = drops.pop("early", 0)
        assert early <= 1, (side, st["sample_drops"])
        assert sum(drops.values()) == 0, (side, st["sample_drops"])  # nothing malformed or out of order
        # while the scenario ran, late ones are rare: measured 0-1 in a window. Before it, a start-up
        # on a loaded host may drop a backlog (CI once counted 180 stale of the slave's 1,118 samples
        # since its start, beside the other test worker, and did not say when): printed, not judged
        late = win["sample_drops"].get("stale", 0)
        print(f"{side}: drops since start {st['sample_drops']}, in the window {win['sample_drops']}")
        assert late <= 0.01 * win["samples_received"], (side, win)
        assert win["samples_received"] > 0.8 * 200 * out["seconds"], (side, win)  # 200 Hz, all of it used
    # the same free-space chirp as on loopback: the simulator puts its L2 errors over the first
    # 10 s at 0.32-0.37 deg (theta_m - theta_s) and 0.37-0.42 deg (theta_d - theta_s), between the
    # ideal rig and one tick of latency; measured across the veth 0.31 / 0.35 deg. Allowed: that
    # band widened by 0.1 deg below and 0.15 above for the probe's window and scheduling noise
    assert 0.22 < out["l2_ms_deg"] < 0.52 and 0.27 < out["l2_ds_deg"] < 0.57
    assert 0.0 < out["rtt_ms_p50"] < 20.0  # measured, and sane for a local link


def test_peer_to_peer_across_two_namespaces(machine: StallWatch) -> None:
    with Hosts("a", "b") as h:
        h.link("a", "10.231.0.1", "b", "10.231.0.2")
        h.spawn("a", ["master", "--rig", "mh", "--listen", "tcp/10.231.0.1:7447", "--connect", "tcp/10.231.0.2:7448"])
        h.spawn("b", ["slave", "--rig", "mh", "--listen", "tcp/10.231.0.2:7448", "--connect", "tcp/10.231.0.1:7447"])
        out = probe(
            h, machine, "a", "--rig", "mh", "--connect", "tcp/10.231.0.1:7447", "--connect", "tcp/10.231.0.2:7448"
        )
        check(out)


def test_each_station_estimates_the_others_clock_and_the_age_of_its_samples(machine: StallWatch) -> None:
    """Old code: the first status across two namespaces showed `rtt -26.5 ms` and nothing about the
    clocks. Namespaces share this machine's clock, so host b's is moved 5 s ahead (the clock of
    another PC, emulated); each station estimates the other's offset from the echoes."""
    from services.loop import CLOCK_OFFSET_ENV

    with Hosts("a", "b") as h:
        h.link("a", "10.233.0.1", "b", "10.233.0.2")
        h.spawn("a", ["master", "--rig", "mh", "--listen", "tcp/10.233.0.1:7447", "--connect", "tcp/10.233.0.2:7448"])
        h.spawn(
            "b",
            ["slave", "--rig", "mh", "--listen", "tcp/10.233.0.2:7448", "--connect", "tcp/10.233.0.1:7447"],
            env={CLOCK_OFFSET_ENV: "5.0"},
        )
        out = probe(
            h, machine, "a", "--rig", "mh", "--connect", "tcp/10.233.0.1:7447", "--connect", "tcp/10.233.0.2:7448"
        )
    m, s = out["status"]["master"], out["status"]["slave"]
    print(
        f"offset: master sees {m['clock_offset_s']:+.4f} s, slave {s['clock_offset_s']:+.4f} s; "
        f"sample age {m['sample_age_s'] * 1e3:.2f} / {s['sample_age_s'] * 1e3:.2f} ms; rtt {m['rtt_s'] * 1e3:.2f} ms"
    )
    assert abs(m["clock_offset_s"] - 5.0) < 0.005 and abs(s["clock_offset_s"] + 5.0) < 0.005
    for st in (m, s):
        assert 0.0 <= st["rtt_s"] < 0.02 and -0.005 < st["sample_age_s"] < 0.02
    check(out)  # and the 5 s cost nothing: no drops, the same tracking


def test_through_a_router_in_a_third_namespace(machine: StallWatch) -> None:
    with Hosts("a", "b", "r") as h:
        h.link("r", "10.232.1.1", "a", "10.232.1.2")
        h.link("r", "10.232.2.1", "b", "10.232.2.2")
        router = ["router", "--listen", "tcp/10.232.1.1:7446", "--listen", "tcp/10.232.2.1:7446"]
        h.spawn("r", router)
        h.wait_listening("r", 7446)  # clients give up at once if their router is not there yet
        h.spawn("a", ["master", "--rig", "mh", "--mode", "client", "--connect", "tcp/10.232.1.1:7446"])
        h.spawn("b", ["slave", "--rig", "mh", "--mode", "client", "--connect", "tcp/10.232.2.1:7446"])
        out = probe(h, machine, "a", "--rig", "mh", "--mode", "client", "--connect", "tcp/10.232.1.1:7446")
        check(out)


CONNECT = (
    "import socket, sys\ns = socket.socket(); s.settimeout(2.0)\nprint(s.connect_ex((sys.argv[1], int(sys.argv[2]))))\n"
)


def can_connect(h: Hosts, host: str, addr: str, port: int) -> bool:
    r = h.run(host, ["-c", CONNECT, addr, str(port)])
    return r.stdout.strip() == "0"


def test_dashboard_default_bind_is_loopback_only() -> None:
    """From another host the dashboard's port is closed unless --host opens it."""
    with Hosts("a", "b") as h:
        h.link("a", "10.237.0.1", "b", "10.237.0.2")
        h.spawn("a", ["dashboard", "--port", "8080", "--connect", "tcp/127.0.0.1:9"])
        h.wait_listening("a", 8080)
        assert can_connect(h, "a", "127.0.0.1", 8080)  # served on loopback
        assert not can_connect(h, "a", "10.237.0.1", 8080)  # not on the host's other address
        assert not can_connect(h, "b", "10.237.0.1", 8080)  # and not from the other host
        # the control: told to, it is reachable from the other host, so the checks above can fail
        h.spawn("a", ["dashboard", "--host", "0.0.0.0", "--port", "8081", "--connect", "tcp/127.0.0.1:9"])
        h.wait_listening("a", 8081)
        assert can_connect(h, "b", "10.237.0.1", 8081)


def test_two_sites_router_to_router(machine: StallWatch) -> None:
    """Site A: master + router A; site B: slave + router B, which dials router A across the 'WAN'."""
    with Hosts("a", "b", "ra", "rb") as h:
        h.link("ra", "10.238.1.1", "a", "10.238.1.2")  # site A LAN
        h.link("rb", "10.238.2.1", "b", "10.238.2.2")  # site B LAN
        h.link("ra", "10.238.9.1", "rb", "10.238.9.2")  # the WAN between the two routers
        h.spawn("ra", ["router", "--listen", "tcp/10.238.1.1:7446", "--listen", "tcp/10.238.9.1:7446"])
        h.wait_listening("ra", 7446)
        h.spawn("rb", ["router", "--listen", "tcp/10.238.2.1:7446", "--connect", "tcp/10.238.9.1:7446"])
        h.wait_listening("rb", 7446)
        h.spawn("a", ["master", "--rig", "mh", "--mode", "client", "--connect", "tcp/10.238.1.1:7446"])
        h.spawn("b", ["slave", "--rig", "mh", "--mode", "client", "--connect", "tcp/10.238.2.1:7446"])
        out = probe(h, machine, "a", "--rig", "mh", "--mode", "client", "--connect", "tcp/10.238.1.1:7446")
        check(out)
