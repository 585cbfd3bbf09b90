"""``teleop demo``: both stations (and the dashboard, when installed) as separate processes here.

Each child is a fresh interpreter (``python -m services.cli ...``), the equivalent of the ``spawn``
start method, so no Zenoh session is ever forked. On Ctrl-C, SIGTERM or ``--duration`` the demo
sends SIGTERM to every child, waits, kills what is left, and exits; on Linux the children also get
SIGTERM if the demo itself dies (``PR_SET_PDEATHSIG``), so nothing is left behind.
"""

from __future__ import annotations

import argparse
import ctypes
import importlib.util
import json
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import Any

from services.signals import stop_on_signals

PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


def spawn(args: list[str]) -> subprocess.Popen[bytes]:
    """Start ``teleop <args>`` as a child process that dies with this one."""
    preexec = _die_with_parent if sys.platform.startswith("linux") else None
    return subprocess.Popen([sys.executable, "-m", "services.cli", *args], preexec_fn=preexec)


def stop_all(children: list[subprocess.Popen[bytes]], timeout_s: float = 5.0) -> None:
    """SIGTERM every child, wait up to ``timeout_s``, SIGKILL the rest."""
    for p in children:
        if p.poll() is None:
            p.terminate()
    deadline = time.monotonic() + timeout_s
    for p in children:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


#: The demo's default: free space, then the soft wall, then the stiff wall, round and round.
TOUR = ("free-space", "contact-soft", "contact-stiff")


def port_in_use(port: int, host: str = "127.0.0.1") -> bool:
    """True when something already listens on ``host:port`` (a bind there fails)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        # as a listener binds: a port left in TIME_WAIT by a demo just stopped is free again
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError:
            return True
    return False


def busy_port_message(args: argparse.Namespace) -> str | None:
    """One line naming the demo's first busy port and what to do, or None when all are free."""
    wanted = [("master station", args.master_port), ("slave station", args.slave_port)]
    if not args.no_dashboard:
        wanted.append(("dashboard", args.port))
    if getattr(args, "foxglove", False):
        wanted.append(("Foxglove server", args.foxglove_port))
    for what, port in wanted:
        if port_in_use(port):
            taken = {p for _, p in wanted}
            free = [p for p in range(port + 10, port + 200) if p not in taken and not port_in_use(p)][:3]
            hint = (
                f"teleop demo --master-port {free[0]} --slave-port {free[1]} --port {free[2]}"
                if len(free) == 3
                else "choose other ports with --master-port, --slave-port and --port"
            )
            return (
                f"teleop demo: port {port} ({what}) is already in use on 127.0.0.1 — is another demo or "
                f"station running? Stop it, or pick free ports: {hint}"
            )
    return None


def ended_by_itself(now_name: Any, left_seen_s: float, elapsed_s: float, duration_s: float) -> bool:
    """Whether the tour's scenario ended by itself (the stations went to ``manual`` at its end)
    rather than someone starting or stopping one: the last remaining time seen was about zero, or
    the tour's own clock says the scenario's time is up (a loaded machine's polls may last see 2 s
    left; the old test of the remaining time alone then ended the tour with "started by hand")."""
    return now_name == "manual" and (left_seen_s <= 1.0 or elapsed_s >= duration_s - 1.0)


def _tour(args: argparse.Namespace, connect: list[str], stop: threading.Event) -> None:
    """Arm the stations once they link (they start disarmed: bilateral/arming.py), then (``--scenario
    tour``) start the tour's scenarios one after another on both stations, until the user takes over.

    A scenario that ends by itself (the stations go back to ``manual`` at its end) moves the tour
    on; one the user starts or stops from the CLI or the dashboard ends the tour, which says so.
    """
    import zenoh

    from protocol.client import arm, ask

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    try:
        deadline = time.monotonic() + 30.0

        def linked() -> bool:  # both answer, and each hears the other (arming before that is refused)
            st = [ask(session, args.rig, s, "status", timeout_s=0.5) for s in ("master", "slave")]
            return all(r.ok and r.data.get("link") == "ok" for r in st)

        while not stop.is_set() and not linked():
            if time.monotonic() > deadline:
                print("teleop demo: the stations did not link within 30 s; no tour", file=sys.stderr, flush=True)
                return
            stop.wait(0.2)
        armed, line = False, "the stations did not link"
        while not stop.is_set() and time.monotonic() < deadline + 30.0:
            armed, line = arm(session, args.rig)
            if armed:
                break
            stop.wait(1.0)  # (the link blinked in between: the arm is refused; ask again)
        if stop.is_set():
            return
        out = sys.stdout if armed else sys.stderr
        print(f"teleop demo: {line}" + ("" if armed else "; `teleop arm` to try again"), file=out, flush=True)
        if not armed or args.scenario != "tour":
            return
        step = 0
        while not stop.is_set():
            name = TOUR[step % len(TOUR)]
            replies = [ask(session, args.rig, s, "scenario.start", {"name": name}) for s in ("master", "slave")]
            if not all(r.ok for r in replies):
                print(f"teleop demo: tour could not start {name}: {replies}", file=sys.stderr, flush=True)
                return
            duration = float(replies[0].data.get("duration_s") or 0.0)
            print(f"teleop demo: tour: {name} ({duration:g} s)", flush=True)
            started, left = time.monotonic(), float("inf")
            while not stop.wait(0.25):
                st = ask(session, args.rig, "master", "status", timeout_s=1.0)
                if not st.ok:
                    continue
                now_name, remaining = st.data.get("scenario"), st.data.get("scenario_remaining_s")
                if now_name == name:
                    left = remaining if remaining is not None else left
                    continue
                if ended_by_itself(now_name, left, time.monotonic() - started, duration):
                    break  # next stop of the tour
                print(
                    f"teleop demo: tour stopped: {now_name} was started by hand (the stations run on; Ctrl-C "
                    "and `teleop demo` again to tour again, or start any scenario with `teleop scenario start NAME`)",
                    flush=True,
                )
                return
            step += 1
    finally:
        session.close()  # type: ignore[no-untyped-call]


def run_demo(args: argparse.Namespace) -> int:
    """Start, report where to look, wait for a stop, stop everything."""
    busy = busy_port_message(args)
    if busy:
        print(busy, file=sys.stderr, flush=True)
        return 2
    stop = threading.Event()
    stop_on_signals(stop)
    mp, sp = f"tcp/127.0.0.1:{args.master_port}", f"tcp/127.0.0.1:{args.slave_port}"
    connect = ["--connect", mp, "--connect", sp]
    common = ["--rig", args.rig]
    start_in = "manual" if args.scenario == "tour" else args.scenario
    children = [
        spawn(
            ["master", "--rate-hz", str(args.rate_hz), "--scenario", start_in, *common, "--listen", mp, "--connect", sp]
        ),
        spawn(
            ["slave", "--rate-hz", str(args.rate_hz), "--scenario", start_in, *common, "--listen", sp, "--connect", mp]
        ),
    ]
    dashboard = not args.no_dashboard and importlib.util.find_spec("web_ui.dashboard") is not None
    if dashboard:
        children.append(spawn(["dashboard", "--port", str(args.port), *common, *connect]))
    if args.foxglove:
        children.append(spawn(["foxglove", "--port", str(args.foxglove_port), *common, *connect]))
    default_net = (args.master_port, args.slave_port, args.rig) == (7447, 7448, "default")
    tools = "" if default_net else " " + " ".join([*common, *connect])
    tour: threading.Thread | None = None
    try:
        print(
            f"teleop demo: master (pid {children[0].pid}) and slave (pid {children[1].pid}) running at "
            f"{args.rate_hz:g} Hz on loopback ({mp}, {sp}), rig {args.rig!r}",
            flush=True,
        )
        if dashboard:
            print(f"  dashboard: http://127.0.0.1:{args.port}", flush=True)
        if args.foxglove:
            print(
                f"  foxglove:  ws://127.0.0.1:{args.foxglove_port} (Open connection → Foxglove WebSocket; "
                "layout docs/foxglove-layout.json)",
                flush=True,
            )
        if args.scenario == "tour":
            print(
                "  showing:   a tour — free space, the soft wall, the stiff wall, looping; starting any "
                "scenario yourself ends it",
                flush=True,
            )
        else:
            print(f"  showing:   {args.scenario}", flush=True)
        print(
            f"  watch:     teleop status --watch{tools}\n"
            f"  change:    teleop scenario start contact-stiff{tools} | "
            f"teleop delay set --m2s 80ms --s2m 80ms{tools} | teleop disarm{tools} | teleop arm{tools}\n"
            "  stop:      Ctrl-C",
            flush=True,
        )
        tour = threading.Thread(target=_tour, args=(args, [mp, sp], stop), daemon=True)
        tour.start()
        end = time.monotonic() + args.duration if args.duration else None
        while not stop.is_set():
            if any(p.poll() is not None for p in children):
                bad = [p for p in children if p.poll() is not None]
                print(f"teleop demo: a child exited (status {bad[0].returncode}); stopping", file=sys.stderr)
                return 1
            if end is not None and time.monotonic() >= end:
                break
            stop.wait(0.2)
        return 0
    finally:
        stop.set()
        if tour is not None:
            tour.join(timeout=3.0)
        stop_all(children)
        print("teleop demo: stopped", flush=True)
