"""RTT and one-way sample latency across network namespaces (``teleop bench multihost``).

Master and slave in two namespaces joined by veth pairs: peer to peer over TCP, through a router in
a third namespace over TCP, and through the router with TLS + passwords + access control
(deploy/secure). At 200 Hz and 1 kHz: the stations' measured RTT (which includes each side waiting
for its next tick) and the one-way latency of a sample published with the stations' settings.
Prints, asserts nothing. Needs root and iproute2.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from services.testbed.netns import Hosts, why_not
from services.testbed.secure import setup_dir

ADDR = {"a": "10.236.1.2", "b": "10.236.2.2", "r1": "10.236.1.1", "r2": "10.236.2.1"}


def _setups(tmp: Path) -> list[tuple[str, dict[str, list[str]]]]:
    p2p = {
        "master": ["--listen", "tcp/10.236.0.1:7447", "--connect", "tcp/10.236.0.2:7448"],
        "slave": ["--listen", "tcp/10.236.0.2:7448", "--connect", "tcp/10.236.0.1:7447"],
        "tool": ["--connect", "tcp/10.236.0.1:7447", "--connect", "tcp/10.236.0.2:7448"],
        "tx": ["--listen", "tcp/10.236.0.1:7450"],
        "rx": ["--connect", "tcp/10.236.0.1:7450"],
    }
    routed = {
        "router": ["--listen", f"tcp/{ADDR['r1']}:7446", "--listen", f"tcp/{ADDR['r2']}:7446"],
        "master": ["--mode", "client", "--connect", f"tcp/{ADDR['r1']}:7446"],
        "slave": ["--mode", "client", "--connect", f"tcp/{ADDR['r2']}:7446"],
        "tool": ["--mode", "client", "--connect", f"tcp/{ADDR['r1']}:7446"],
        "tx": ["--mode", "client", "--connect", f"tcp/{ADDR['r1']}:7446"],
        "rx": ["--mode", "client", "--connect", f"tcp/{ADDR['r2']}:7446"],
    }
    sec = setup_dir(tmp, f"IP:{ADDR['r1']}", f"IP:{ADDR['r2']}")

    def cfg(who: str, side: str) -> list[str]:
        return ["--zenoh-config", str(sec / f"{who}.json5"), "--connect", f"tls/{ADDR[side]}:7446"]

    secure = {
        "router": [
            "--zenoh-config",
            str(sec / "router.json5"),
            "--listen",
            f"tls/{ADDR['r1']}:7446",
            "--listen",
            f"tls/{ADDR['r2']}:7446",
        ],
        "master": cfg("master", "r1"),
        "slave": cfg("slave", "r2"),
        "tool": cfg("cli", "r1"),
        "tx": cfg("master", "r1"),
        "rx": cfg("slave", "r2"),
    }
    return [("peer to peer, TCP", p2p), ("router, TCP", routed), ("router, TLS + password + ACL", secure)]


def _run(name: str, s: dict[str, list[str]], rate: float, n: int, secs: float) -> dict[str, Any]:
    routed = "router" in s
    with Hosts("a", "b", "r") as h:
        if routed:
            h.link("r", ADDR["r1"], "a", ADDR["a"])
            h.link("r", ADDR["r2"], "b", ADDR["b"])
            h.spawn("r", ["router", *s["router"]])
            h.wait_listening("r", 7446)
        else:
            h.link("a", "10.236.0.1", "b", "10.236.0.2")
        normal = ["--rt-priority", "0"]  # the stations' default scheduling
        h.spawn("a", ["master", "--rig", "mh", "--rate-hz", str(rate), *normal, *s["master"]])
        h.spawn("b", ["slave", "--rig", "mh", "--rate-hz", str(rate), *normal, *s["slave"]])
        r = h.run("a", ["-m", "services.testbed.probe", "--rig", "mh", "--seconds", str(secs), *s["tool"]])
        if r.returncode != 0:
            raise SystemExit(f"{name}: probe failed: {r.stderr.strip()}")
        probe = json.loads(r.stdout.strip().splitlines()[-1])
        rx = subprocess.Popen(
            h.command(
                "b", [sys.executable, "-m", "bench.oneway", "--role", "rx", "--rig", "ow", "--n", str(n), *s["rx"]]
            ),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=Path(__file__).resolve().parents[1],
        )
        tx = h.run(
            "a", ["-m", "bench.oneway", "--role", "tx", "--rig", "ow", "--n", str(n), "--rate-hz", str(rate), *s["tx"]]
        )
        out, err = rx.communicate(timeout=120)
        lat = np.asarray(json.loads(out.strip().splitlines()[-1])) * 1e6 if out.strip() else np.array([np.nan])
        if tx.returncode != 0:
            raise SystemExit(f"{name}: sender failed: {tx.stderr.strip()}")
    return {
        "setup": name,
        "rate": rate,
        "rtt_p50": probe["rtt_ms_p50"],
        "rtt_p99": probe["rtt_ms_p99"],
        "ow_p50": float(np.nanpercentile(lat, 50)),
        "ow_p99": float(np.nanpercentile(lat, 99)),
        "ow_max": float(np.nanmax(lat)),
        "n": int(np.isfinite(lat).sum()),
        "l2_ms": probe["l2_ms_deg"],
    }


def main(quick: bool = False) -> int:
    reason = why_not()
    if reason:
        print(f"teleop bench multihost: skipped: {reason}")
        return 0
    n, secs = (300, 3.0) if quick else (2000, 6.0)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, s in _setups(Path(tmp)):
            for rate in (200.0, 1000.0):
                print(f"{name} at {rate:g} Hz ...", file=sys.stderr, flush=True)
                rows.append(_run(name, s, rate, n, secs))
    print("# teleop bench multihost: two namespaces on one machine\n")
    print(
        "| setup | rate (Hz) | RTT p50 (ms) | RTT p99 (ms) | one-way p50 (µs) | one-way p99 (µs) | "
        "one-way max (µs) | samples | θm−θs L2 (deg) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['setup']} | {r['rate']:g} | {r['rtt_p50']:.2f} | {r['rtt_p99']:.2f} | {r['ow_p50']:.0f} | "
            f"{r['ow_p99']:.0f} | {r['ow_max']:.0f} | {r['n']} | {r['l2_ms']:.3f} |"
        )
    print(
        "\n(RTT is what the stations measure: network both ways plus each side's wait for its next tick,"
        " up to one period each)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main("--quick" in sys.argv))
