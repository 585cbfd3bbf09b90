"""An independent client of the teleoperation stations: live angles, and one gain set.

Written from docs/protocol.md alone, with plain Zenoh and msgpack and no project imports, to show
that the wire protocol is enough for a third party. Prints each station's newest angle once a
second, then (with --set) sends one gains.set request and prints the reply.

    python examples/client.py --connect tcp/127.0.0.1:7447 --seconds 3 --set slave lambda=7
"""

import argparse
import struct
import time

import msgpack
import zenoh

VERSION = 4


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--connect", action="append", default=[], help="a station's Zenoh endpoint (repeatable)")
    p.add_argument("--rig", default="default")
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--set", nargs=2, metavar=("SIDE", "NAME=VALUE"), help="e.g. slave lambda=7")
    args = p.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", str(args.connect).replace("'", '"'))
    conf.insert_json5("scouting/multicast/enabled", "false")
    newest: dict[str, float] = {}

    def on_telemetry(sample: zenoh.Sample) -> None:
        msg = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        if not isinstance(msg, dict) or msg.get("t") != "tm" or msg.get("v") != VERSION:
            return  # not a telemetry batch of this version: drop it
        blob = msg["ch"].get("theta_rad", b"")
        if blob and len(blob) % 4 == 0:
            newest[msg["side"]] = struct.unpack(f"<{len(blob) // 4}f", blob)[-1] * 180.0 / 3.141592653589793

    with zenoh.open(conf) as session:
        sub = session.declare_subscriber(f"teleop/{args.rig}/telemetry/*", on_telemetry)
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            time.sleep(1.0)
            shown = ", ".join(f"{side} {deg:+.3f}" for side, deg in sorted(newest.items()))
            print("angles [deg]: " + shown, flush=True)
        if args.set:
            side, assignment = args.set
            name, value = assignment.split("=")
            request = {"t": "rq", "v": VERSION, "op": "gains.set", "args": {"values": {name: float(value)}}}
            for reply in session.get(f"teleop/{args.rig}/ctl/{side}", payload=msgpack.packb(request), timeout=2.0):
                body = msgpack.unpackb((reply.ok or reply.err).payload.to_bytes(), raw=False)
                ok = body.get("ok")
                print(f"{side}: " + ("ok " + str(body["data"]) if ok else "rejected: " + body.get("error", "")))
        sub.undeclare()


if __name__ == "__main__":
    main()
