"""`teleop status`: both stations at a glance, or as JSON."""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

from protocol.status import KEYS, StationStatus
from services.cli.common import (
    fmt_delay,
    print_json,
    tool_session,
)
from services.zenoh_setup import add_zenoh_arguments

#: Every key of a station's status (protocol/status.py; an offline station has them all, null).
STATUS_KEYS = KEYS


def status_snapshot(session: Any, rig: str, timeout_s: float = 1.5) -> dict[str, dict[str, Any]]:
    """Both stations' status, ``online`` from liveliness (see README for the fields)."""
    from protocol.client import ask, disagreements, online

    alive = online(session, rig)
    out: dict[str, dict[str, Any]] = {}
    for side in ("master", "slave"):
        if side in alive:
            r = ask(session, rig, side, "status", timeout_s=timeout_s)
            if r.ok:
                out[side] = {**r.data, "online": True}
                continue
            out[side] = {"online": True, "error": r.error}
        else:
            out[side] = {"online": False}
        out[side] = {**StationStatus.offline(), **out[side]}
        out[side]["link"] = out[side]["link"] or "lost"
    differ = disagreements(out["master"], out["slave"])
    for side in out:
        out[side]["disagreements"] = differ
    return out


def why_offline(session: Any, args: argparse.Namespace, missing: list[str]) -> str:
    """One line on why ``missing`` stations are not seen: nothing answered at the endpoints, or the
    rig's name is not one that answers (with the rigs that do)."""
    from protocol import keys

    endpoints = ", ".join(args.connect or []) or "the loopback defaults"
    info = session.info
    if not list(info.peers_zid()) and not list(info.routers_zid()):
        return (
            f"{' and '.join(missing)} offline: nothing answered at {endpoints} (no Zenoh peer or router "
            "connected); is a station or a router running there, and is the port open?"
        )
    rigs: set[str] = set()
    try:
        for r in session.liveliness().get("teleop/*/alive/*", timeout=1.0):
            if r.ok is not None:
                parts = str(r.ok.key_expr).split("/")
                if len(parts) == 4:
                    rigs.add(parts[1])
    except Exception:
        pass
    others = sorted(rigs - {args.rig})
    if args.rig not in rigs:
        return f"no station of rig {args.rig!r} is online (connected to {endpoints}); " + (
            f"rigs that answer: {', '.join(others)} (--rig NAME)" if others else "no rig answers there"
        )
    return f"{' and '.join(missing)} of rig {args.rig!r} offline ({keys.alive(args.rig)} not seen)"


def run(args: argparse.Namespace) -> int:
    session = tool_session(args)
    try:
        while True:
            snap = status_snapshot(session, args.rig)
            if args.json:
                print_json(snap)
            else:
                for side, st in snap.items():
                    if not st["online"]:
                        print(f"{side:<6}  OFFLINE")
                        continue
                    if st.get("error"):
                        print(f"{side:<6}  online, but: {st['error']}")
                        continue
                    rtt = st["rtt_s"]
                    print(
                        f"{side:<6}  online  {st['rate_hz'] or 0.0:7.1f} Hz  misses {st['deadline_misses']:<5} "
                        f"rtt {'-' if rtt is None else f'{rtt * 1e3:.1f} ms':<9} link {st['link']:<5} "
                        f"delay {fmt_delay(st['delay_s'])}"
                    )
                    left = st.get("scenario_remaining_s")
                    print(
                        f"        scenario {st['scenario']} ({st['scenario_time_s']:.1f} s"
                        + (f", {max(left, 0.0):.1f} s left" if left is not None else "")
                        + f"), link trips {st.get('link_trips', 0)}, {st['controller']}+"
                        f"{st['observer']}, θ {math.degrees(st['theta_rad']):+.2f} deg, tracking error "
                        f"{math.degrees(st['tracking_error_rad']):+.3f} deg, τ̂ {st['tau_hat_nm']:+.3f} N m, "
                        f"drops {sum(st['sample_drops'].values())}"
                    )
                    age, off = st.get("sample_age_s"), st.get("clock_offset_s")
                    print(
                        f"        arming {st.get('arming')} ({st.get('arming_why')}); peer sample age "
                        + ("-" if age is None else f"{age * 1e3:.1f} ms")
                        + ", peer clock "
                        + ("-" if off is None else f"{off * 1e3:+.1f} ms")
                        + " from this one"
                    )
                    e = st.get("energy") or {}
                    print(
                        f"        coupling {st.get('coupling')}"
                        + (" (the peer runs another!)" if st.get("coupling_mismatch") else "")
                        + f": W {e.get('w_j', 0.0):.4f} J, PC dissipated {e.get('pc_dissipated_j', 0.0):.4f} J"
                        + (f"; {st['refused']}" if st.get("refused") else "")
                    )
                for line in snap["master"]["disagreements"]:
                    print(f"warning: the stations disagree on the {line}")
            if not args.watch:
                missing = [side for side, st in snap.items() if not st["online"]]
                if missing:
                    print(f"teleop status: {why_offline(session, args, missing)}", file=sys.stderr)
                    return 1
                return 0
            time.sleep(1.0)
            print()
    except KeyboardInterrupt:
        return 0
    finally:
        session.close()


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    stt = sub.add_parser("status", help="both stations at a glance")
    stt.add_argument("--json", action="store_true", help="one JSON object with master and slave (see README)")
    stt.add_argument("--watch", action="store_true", help="repeat every second")
    add_zenoh_arguments(stt)
    stt.set_defaults(func=run)
