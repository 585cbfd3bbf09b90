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
import signal
import subprocess
import sys
import threading
import time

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


def run_demo(args: argparse.Namespace) -> int:
    """Start, report where to look, wait for a stop, stop everything."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    common = ["--rig", args.rig]
    children = [
        spawn(["master", "--rate-hz", str(args.rate_hz), "--scenario", args.scenario, *common]),
        spawn(["slave", "--rate-hz", str(args.rate_hz), "--scenario", args.scenario, *common]),
    ]
    dashboard = not args.no_dashboard and importlib.util.find_spec("web_ui.dashboard") is not None
    if dashboard:
        children.append(spawn(["dashboard", "--port", str(args.port), *common]))
    try:
        print(f"teleop demo: master (pid {children[0].pid}) and slave (pid {children[1].pid}) running at "
              f"{args.rate_hz:g} Hz on loopback, rig {args.rig!r}", flush=True)
        if dashboard:
            print(f"  dashboard: http://127.0.0.1:{args.port}", flush=True)
        print("  watch:     teleop status --watch\n"
              "  steer:     teleop scenario start contact-soft | teleop delay set --m2s 80ms --s2m 80ms\n"
              "  stop:      Ctrl-C", flush=True)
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
        stop_all(children)
        print("teleop demo: stopped", flush=True)
