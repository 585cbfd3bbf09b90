"""One-way sample latency over Zenoh on loopback beside a raw UDP socket pair, and codec cost
(``teleop bench link``).

Two processes (spawned, never forked) on this machine: a sender stamps each control sample with
its monotonic clock and publishes it as the stations do (express, real-time priority, drop on
congestion); a receiver stamps its arrival on the same clock. The same pair then exchanges the
same bytes over a plain UDP socket, the floor. Prints p50/p99/max and the ratio; asserts nothing.
Target (issue 3): Zenoh p50 within 2x of raw UDP.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import socket
import sys
import time
from typing import Any

import numpy as np

from bilateral.sample import Sample
from protocol.messages import ControlSample
from services.testbed.rig import free_port


def _zenoh_config(listen: list[str], connect: list[str], lowlatency: bool = False) -> Any:
    import zenoh

    c = zenoh.Config()
    if lowlatency:  # Zenoh's low-latency transport: no batching, no QoS priorities; both ends must set it
        c.insert_json5("transport/unicast/lowlatency", "true")
        c.insert_json5("transport/unicast/qos/enabled", "false")
    c.insert_json5("mode", '"peer"')
    c.insert_json5("listen/endpoints", json.dumps(listen))
    c.insert_json5("connect/endpoints", json.dumps(connect))
    c.insert_json5("scouting/multicast/enabled", "false")
    return c


def _receiver(kind: str, port: int, n: int, ready: Any, out: Any) -> None:
    arrivals: list[float] = []
    sent: list[float] = []
    if kind.startswith("zenoh"):
        import zenoh

        session = zenoh.open(_zenoh_config([f"tcp/127.0.0.1:{port}"], [], kind == "zenoh-lowlatency"))
        try:

            def on(s: Any) -> None:
                now = time.monotonic()
                c = ControlSample.decode(s.payload.to_bytes())
                arrivals.append(now)
                sent.append(c.t_s)

            sub = session.declare_subscriber("bench/link", on)
            ready.set()
            end = time.monotonic() + 60
            while len(arrivals) < n and time.monotonic() < end:
                time.sleep(0.01)
            sub.undeclare()
        finally:
            session.close()
    else:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", port))
        sock.settimeout(5.0)
        ready.set()
        try:
            while len(arrivals) < n:
                data = sock.recv(512)
                now = time.monotonic()
                arrivals.append(now)
                sent.append(ControlSample.decode(data).t_s)
        except TimeoutError:
            pass
        finally:
            sock.close()
    out.put((np.asarray(arrivals) - np.asarray(sent)).tolist())


def paced_samples(n: int, rate_hz: float, send: Any) -> None:
    """Send ``n`` ControlSamples at ``rate_hz``, each stamped with the monotonic clock as it leaves."""
    period = 1.0 / rate_hz
    t = time.monotonic()
    for i in range(n):
        t += period
        while time.monotonic() < t:
            time.sleep(max(0.0, t - time.monotonic() - 2e-4))
        send(ControlSample.encode(Sample(i, time.monotonic(), 0.1, 0.0, 0.0, i - 1, 0.001)))


def _sender(kind: str, port: int, n: int, rate_hz: float, ready: Any) -> None:
    ready.wait(30)
    if kind.startswith("zenoh"):
        import zenoh

        session = zenoh.open(_zenoh_config([], [f"tcp/127.0.0.1:{port}"], kind == "zenoh-lowlatency"))
        try:
            pub = session.declare_publisher(
                "bench/link",
                express=True,
                priority=zenoh.Priority.REAL_TIME,
                congestion_control=zenoh.CongestionControl.DROP,
            )
            time.sleep(1.0)  # let the route settle
            paced_samples(n + 50, rate_hz, pub.put)
            time.sleep(0.5)
            pub.undeclare()
        finally:
            session.close()
    else:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        paced_samples(n + 50, rate_hz, lambda b: sock.sendto(b, ("127.0.0.1", port)))
        sock.close()


def one_way(kind: str, rate_hz: float, n: int) -> np.ndarray:
    """One-way latencies [s] of ``n`` samples sent at ``rate_hz``."""
    ctx = mp.get_context("spawn")
    ready, out = ctx.Event(), ctx.Queue()
    port = free_port()
    rx = ctx.Process(target=_receiver, args=(kind, port, n, ready, out))
    tx = ctx.Process(target=_sender, args=(kind, port, n, rate_hz, ready))
    rx.start()
    tx.start()
    lat = np.asarray(out.get(timeout=120))
    tx.join(30)
    rx.join(30)
    return lat


def codec_cost(n: int = 50000) -> tuple[float, float]:
    """Mean encode and decode time of one ControlSample [us]."""
    s = Sample(123456, 1234.5678, 0.1234, -0.5, 0.25, 123455, 0.0031)
    t0 = time.perf_counter()
    for _ in range(n):
        b = ControlSample.encode(s)
    t1 = time.perf_counter()
    for _ in range(n):
        ControlSample.decode(b)
    t2 = time.perf_counter()
    return (t1 - t0) / n * 1e6, (t2 - t1) / n * 1e6


KINDS = {
    "udp": "raw UDP socket (the floor)",
    "zenoh": "Zenoh TCP, station settings (express, real-time priority)",
    "zenoh-lowlatency": "Zenoh TCP, lowlatency transport (deploy option)",
}


def main(quick: bool = False) -> int:
    n = 500 if quick else 3000
    print(f"# teleop bench link: one-way latency on loopback, {n} samples per row\n")
    print("| transport | send rate (Hz) | p50 (µs) | p99 (µs) | max (µs) | p50 / UDP p50 |")
    print("|---|---:|---:|---:|---:|---:|")
    for rate in (200.0, 1000.0):
        res = {}
        for kind in KINDS:
            print(f"measuring {kind} at {rate:g} Hz ...", file=sys.stderr, flush=True)
            res[kind] = one_way(kind, rate, n) * 1e6
        base = np.percentile(res["udp"], 50)
        for kind in KINDS:
            lat = res[kind]
            print(
                f"| {KINDS[kind]} | {rate:g} | "
                f"{np.percentile(lat, 50):.0f} | {np.percentile(lat, 99):.0f} | {lat.max():.0f} | "
                f"{np.percentile(lat, 50) / base:.2f} |"
            )
    enc, dec = codec_cost(10000 if quick else 50000)
    print(f"\n| codec (ControlSample, {len(ControlSample.encode(Sample(1, 1.0, 0.1, 0.0, 0.0, 0, 0.0)))} bytes) | µs |")
    print("|---|---:|")
    print(f"| encode | {enc:.2f} |\n| decode + validate | {dec:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main("--quick" in sys.argv))
