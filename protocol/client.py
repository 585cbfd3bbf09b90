"""Talking to running stations (CLI, dashboard, tests): control queries and liveliness.

Duck-typed on the Zenoh session, so this package needs no Zenoh import of its own.

A station that is not running, or not reachable, shows up as a reply error naming the side and
"no reply", never as a hang: every query has a timeout.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
from typing import Any

from protocol import keys
from protocol.messages import READ_ONLY_OPS, DecodeError, Reply, Request

#: Who sends this process's requests (the query's attachment; stations record it beside each request).
IDENTITY = f"{os.path.basename(sys.argv[0]) or 'python'} pid {os.getpid()} on {socket.gethostname()}"

#: Requests that put a rig in its safe state: sent at real-time priority, served before anything else.
SAFETY_OPS = ("safe", "scenario.stop", "disarm")


def ask(
    session: Any, rig: str, side: str, op: str, args: dict[str, Any] | None = None, timeout_s: float = 2.0
) -> Reply:
    """Send one control request to a station and return its reply.

    Returns:
        The station's reply, or a not-ok reply saying why none came back.
    """
    payload = Request(op, args or {}).encode()
    t0 = time.monotonic()
    who = IDENTITY.encode()
    # a request that changes nothing goes to the read-only key (an observer may ask it there)
    key = keys.info(rig, side) if op in READ_ONLY_OPS else keys.control(rig, side)
    try:
        zenoh = sys.modules.get("zenoh")  # the session's library, loaded by whoever opened it
        if op in SAFETY_OPS and zenoh is not None:  # ahead of any traffic on the wire (priority lanes)
            replies = session.get(
                key, payload=payload, timeout=timeout_s, priority=zenoh.Priority.REAL_TIME, express=True, attachment=who
            )
        else:
            replies = session.get(key, payload=payload, timeout=timeout_s, attachment=who)
        for r in replies:
            body = r.ok if r.ok is not None else r.err
            try:
                return Reply.decode(body.payload.to_bytes())
            except DecodeError as err:
                return Reply(False, error=f"{side}: unreadable reply ({err})")
    except Exception as err:
        return Reply(False, error=f"{side}: query failed: {err}")
    waited = time.monotonic() - t0
    if waited < 0.9 * timeout_s:  # Zenoh knew at once that nothing serves the key
        return Reply(
            False,
            error=f"{side}: no station answers on {key} (is `teleop {side}` "
            f"running with --rig {rig}, reachable, may this identity query it, "
            "and is it not flooded?)",
        )
    return Reply(False, error=f"{side}: no reply within {timeout_s:g} s (is `teleop {side}` running and reachable?)")


def switch_coupling(
    session: Any, rig: str, kind: str, params: dict[str, Any] | None = None, notes: list[str] | None = None
) -> dict[str, Reply]:
    """Switch both stations to the coupling ``kind`` (with dotted ``params``), or neither.

    Each station switches at its next tick boundary. If one refuses, the one that switched is put
    back on its previous coupling (a line in ``notes`` says so): the stations never stay on two
    different couplings because of this call.
    """
    before = {s: ask(session, rig, s, "coupling.show") for s in keys.SIDES}
    if not all(r.ok for r in before.values()):
        return before
    req = {"kind": kind, "params": dict(params or {})}
    replies = {s: ask(session, rig, s, "coupling.set", req) for s in keys.SIDES}
    if any(r.ok for r in replies.values()) and not all(r.ok for r in replies.values()):
        for s, r in replies.items():
            if r.ok:
                old = before[s].data
                back = {
                    "kind": old["coupling"],
                    "params": {f"{old['coupling']}.{k}": v for k, v in old["params"].items()},
                }
                ask(session, rig, s, "coupling.set", back)
                if notes is not None:
                    notes.append(f"{s}: switched back to {old['coupling']} (the other station refused)")
    return replies


#: Above this one-way delay a change of the delay moves stations still on the direct coupling to
#: :data:`DELAY_COUPLING` (the direct coupling bounces off a stiff wall from 1 s; mmt holds it to 2 s:
#: ``teleop experiment delay``).
DELAY_COUPLING_ABOVE_S = 0.1
DELAY_COUPLING = "mmt"


def set_delay(
    session: Any,
    rig: str,
    link: dict[str, float],
    sides: tuple[str, ...] = keys.SIDES,
    keep_coupling: bool = False,
    notes: list[str] | None = None,
) -> dict[str, Reply]:
    """Set the network emulation (``{m2s_s, s2m_s, jitter_s, loss}``, any of them; the others stay)
    on ``sides``, the one policy the CLI and the dashboard share: above 100 ms one way, stations
    still on ``direct`` switch to ``mmt`` together (a line in ``notes`` says so), unless
    ``keep_coupling``; a coupling the user chose is left alone."""
    replies = {s: ask(session, rig, s, "delay.set", link) for s in sides}
    shown = [r.data for r in replies.values() if r.ok]
    if keep_coupling or not shown or not all(r.ok for r in replies.values()):
        return replies
    if max(max(d["m2s_s"], d["s2m_s"]) for d in shown) <= DELAY_COUPLING_ABOVE_S:
        return replies
    now = {s: ask(session, rig, s, "coupling.show") for s in keys.SIDES}
    if not all(r.ok and r.data["coupling"] == "direct" for r in now.values()):
        return replies
    switched = switch_coupling(session, rig, DELAY_COUPLING, notes=notes)
    if notes is not None and all(r.ok for r in switched.values()):
        notes.append(
            f"delay above {DELAY_COUPLING_ABOVE_S * 1e3:g} ms: both stations switched from the direct "
            f"coupling to {DELAY_COUPLING} (it holds a stiff contact under delay; `teleop experiment delay` "
            "has the map). Go back with `teleop coupling set direct`, or keep the coupling "
            "(--keep-coupling)."
        )
    return replies


def arm(session: Any, rig: str, wait_s: float = 30.0, poll_s: float = 0.1) -> tuple[bool, str]:
    """Arm both stations (:mod:`bilateral.arming`) and wait until both are armed.

    Each goes to ``aligning`` (the slave glides onto the master's angle); the slave arms once
    aligned, the master when the slave's samples say so. If one refuses, the other is disarmed
    again. Returns (armed, one line saying how or why not).
    """
    replies = {side: ask(session, rig, side, "arm") for side in ("slave", "master")}
    refused = [f"{side}: {r.error}" for side, r in replies.items() if not r.ok]
    if refused:
        for side, r in replies.items():
            if r.ok:
                ask(session, rig, side, "disarm", {"why": "the other station refused to arm"})
        return False, "not armed: " + "; ".join(refused)
    t0 = time.monotonic()
    since = {side: r.data.get("arming_changes", 0) for side, r in replies.items()}
    while True:
        st = {side: ask(session, rig, side, "status").data or {} for side in keys.SIDES}
        states = {side: d.get("arming") for side, d in st.items()}
        if time.monotonic() - t0 > wait_s:
            return False, f"not armed after {wait_s:g} s: master {states['master']}, slave {states['slave']}"
        if any((d.get("arming_changes") or 0) < since[side] for side, d in st.items()):
            time.sleep(poll_s)  # a status from before the arm request (it is refreshed at 10 Hz)
            continue
        if all(v == "armed" for v in states.values()):
            return True, f"armed in {time.monotonic() - t0:.1f} s: {st['slave'].get('arming_why')}"
        down = [f"{side}: {d.get('arming_why')}" for side, d in st.items() if d.get("arming") == "disarmed"]
        if down:
            return False, "not armed: " + "; ".join(down)
        time.sleep(poll_s)


def online(session: Any, rig: str, timeout_s: float = 1.0) -> set[str]:
    """The sides whose liveliness token is visible."""
    out: set[str] = set()
    try:
        for r in session.liveliness().get(keys.alive(rig), timeout=timeout_s):
            if r.ok is not None:
                try:
                    out.add(keys.side_of(str(r.ok.key_expr)))
                except ValueError:
                    pass
    except Exception:
        pass
    return out


class Presence:
    """The sides of a rig whose liveliness token is visible, kept current by a liveliness subscriber
    (tokens that exist when it starts arrive as history; a station that stops or is cut off arrives
    as a DELETE). Unlike :func:`online` it asks nothing: a loaded machine where a query reply takes
    longer than its timeout cannot make a live station look offline. ``close()`` undeclares it."""

    def __init__(self, session: Any, rig: str) -> None:
        self._lock = threading.Lock()
        self._sides: set[str] = set()
        self._sub = session.liveliness().declare_subscriber(keys.alive(rig), self._on, history=True)

    def _on(self, sample: Any) -> None:
        try:
            side = keys.side_of(str(sample.key_expr))
        except ValueError:
            return
        with self._lock:
            if str(sample.kind) == "SampleKind.DELETE":  # by name: protocol does not import zenoh
                self._sides.discard(side)
            else:
                self._sides.add(side)

    def sides(self) -> set[str]:
        with self._lock:
            return set(self._sides)

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:
            pass


def disagreements(master: dict[str, Any], slave: dict[str, Any]) -> list[str]:
    """What two online stations should share but do not (e.g. one restarted in manual while the
    other runs a scenario): one line per difference, empty when they agree or one is offline."""
    if not (master.get("online") and slave.get("online")) or master.get("error") or slave.get("error"):
        return []
    out = []
    for key, label in (
        ("scenario", "scenario"),
        ("wall", "wall"),
        ("delay_s", "network emulation"),
        ("coupling", "coupling"),
    ):
        if master.get(key) != slave.get(key):
            out.append(f"{label}: master {master.get(key)!r}, slave {slave.get(key)!r}")
    return out
