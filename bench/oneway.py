"""One-way sample latency between two processes with the stations' Zenoh settings.

    python -m bench.oneway --role rx --n 2000 [zenoh options]     # prints a JSON list [s]
    python -m bench.oneway --role tx --n 2000 --rate-hz 1000 [zenoh options]

The sender publishes ControlSamples on ``teleop/<rig>/m2s`` (express, real-time priority, drop on
congestion) stamped with its monotonic clock; the receiver stamps arrival on its own. Both clocks
are the same only on one machine (network namespaces included), which is where this is used.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from typing import Any

import zenoh

from bench.link import paced_samples
from protocol import keys
from protocol.messages import ControlSample
from services.zenoh_setup import add_zenoh_arguments, make_config, open_session


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench.oneway")
    p.add_argument("--role", choices=["tx", "rx"], required=True)
    p.add_argument("--n", type=int, default=2000)
    p.add_argument("--rate-hz", type=float, default=200.0)
    p.add_argument("--timeout", type=float, default=60.0)
    add_zenoh_arguments(p)
    args = p.parse_args(argv)
    session = open_session(make_config(args, "tool"))
    key = keys.samples(args.rig, "m2s")
    try:
        if args.role == "rx":
            lat: list[float] = []
            done = threading.Event()

            def on(s: Any) -> None:
                now = time.monotonic()
                lat.append(now - ControlSample.decode(s.payload.to_bytes()).t_s)
                if len(lat) >= args.n:
                    done.set()

            sub = session.declare_subscriber(key, on)
            print("ready", file=sys.stderr, flush=True)
            done.wait(args.timeout)
            sub.undeclare()
            print(json.dumps(lat[: args.n]))
        else:
            pub = session.declare_publisher(
                key, express=True, priority=zenoh.Priority.REAL_TIME, congestion_control=zenoh.CongestionControl.DROP
            )
            time.sleep(1.5)  # routes settle
            paced_samples(args.n + 200, args.rate_hz, pub.put)
            pub.undeclare()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
