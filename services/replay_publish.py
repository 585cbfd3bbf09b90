"""`teleop replay FILE --publish`: a recording's telemetry re-published on a rig, as if live.

Each side's recorded per-tick state goes out in 50 Hz batches on ``teleop/<rig>/telemetry/<side>``
with a status built from the recording (scenario, laws, coupling, delay), and a liveliness token per
side, so `teleop dashboard --rig R` shows the recording as it showed the live run. ``--speed`` scales
time. Control requests are not served: a recording cannot be steered.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

import numpy as np

from bilateral.record import FIELDS
from protocol import keys
from protocol.messages import Telemetry
from protocol.status import StationStatus
from services.recording import config_of, load
from services.requests import link_dict


def _status(side: str, rig: str, cfg: Any, t_start: float, scenario: str) -> dict[str, Any]:
    chosen = cfg.master if side == "master" else cfg.slave
    return StationStatus(
        online=True,
        side=side,
        rig=rig,
        replay=True,
        t_start_mono=t_start,
        controller=chosen.controller,
        observer=chosen.observer,
        coupling=cfg.coupling.kind,
        scenario=scenario,
        wall="",
        link="ok",
        link_state="ok",
        link_trips=0,
        delay_s=link_dict(cfg.link),
        rate_target_hz=1.0 / cfg.dt_s,
        rate_hz=1.0 / cfg.dt_s,
        deadline_misses=0,
    ).to_wire()


def publish(args: argparse.Namespace) -> int:
    from services.zenoh_setup import tool_session

    if not (args.speed > 0 and math.isfinite(args.speed)):
        print("teleop replay: --speed must be a positive number", file=sys.stderr)
        return 2
    msgs = load(args.file)
    cfg = config_of(msgs)
    sides = [s for s in keys.SIDES if msgs.get(f"/{s}/state")]
    if not sides:
        print(f"teleop replay: {args.file} holds no station state to publish", file=sys.stderr)
        return 1
    scenario = next(
        (e["detail"].get("scenario", "") for e in msgs.get("/events", []) if e.get("kind") == "scenario"), cfg.scenario
    )
    states = {s: msgs[f"/{s}/state"] for s in sides}
    dt = cfg.dt_s
    per_batch = max(1, int(round(1.0 / (50.0 * dt))))
    session = tool_session(args)
    pubs = {s: session.declare_publisher(keys.telemetry(args.rig, s)) for s in sides}
    tokens = [session.liveliness().declare_token(keys.alive(args.rig, s)) for s in sides]
    n = max(len(v) for v in states.values())
    try:
        # a replay nobody sees is lost: it starts once a viewer (a dashboard, a recorder) listens
        wait = float(getattr(args, "wait", 10.0))
        end = time.monotonic() + wait
        print(f"teleop replay: waiting up to {wait:g} s for a viewer on rig {args.rig!r}", file=sys.stderr)
        while not any(p.matching_status.matching for p in pubs.values()) and time.monotonic() < end:
            time.sleep(0.05)
        t_start = time.monotonic()
        print(
            f"publishing {args.file} on rig {args.rig!r}: {', '.join(sides)}, {n * dt:.1f} s at {args.speed:g}x",
            file=sys.stderr,
        )
        seq = 0
        for i in range(0, n, per_batch):
            for s in sides:
                rows = states[s][i : i + per_batch]
                if not rows:
                    continue
                ch = {
                    k: np.array([np.nan if r.get(k) is None else r[k] for r in rows], dtype=np.float32) for k in FIELDS
                }
                pubs[s].put(Telemetry(s, seq, ch, _status(s, args.rig, cfg, t_start, scenario)).encode())
            seq += 1
            due = t_start + (i + per_batch) * dt / args.speed
            time.sleep(max(0.0, due - time.monotonic()))
    except KeyboardInterrupt:
        pass
    finally:
        for e in (*tokens, *pubs.values()):
            try:
                e.undeclare()
            except Exception:
                pass
        session.close()
    return 0
