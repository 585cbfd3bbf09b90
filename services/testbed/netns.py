"""Hosts on one machine: Linux network namespaces joined by veth pairs (tests and benchmarks).

Every namespace and address is created here and removed on exit; the addresses (10.23x.0.0/16)
exist only inside the namespaces this module made. Needs root and iproute2; :func:`why_not`
says why a machine cannot (so a test can skip with that reason).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]


def why_not() -> str | None:
    """None if namespaces can be made here, else the reason."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "iproute2 (`ip`) is not installed"
    name = "tp" + uuid.uuid4().hex[:6]
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if r.returncode != 0:
        return f"`ip netns add` failed: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True)
    return None


def _ip(*args: str) -> None:
    r = subprocess.run(["ip", *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip()}")


class Hosts:
    """A set of namespaces ("hosts") and the links between them.

    Usage::

        with Hosts("a", "b") as h:
            h.link("a", "10.231.0.1", "b", "10.231.0.2")
            proc = h.spawn("a", ["master", ...])
    """

    def __init__(self, *names: str) -> None:
        tag = uuid.uuid4().hex[:5]
        self.ns = {n: f"tp{tag}{n}" for n in names}
        self.procs: list[subprocess.Popen[str]] = []
        self._links = 0
        self._tag = tag

    def __enter__(self) -> Hosts:
        try:
            for ns in self.ns.values():
                _ip("netns", "add", ns)
                _ip("-n", ns, "link", "set", "lo", "up")
        except Exception:
            self.close()
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def link(self, a: str, addr_a: str, b: str, addr_b: str, prefix: int = 24) -> tuple[str, str]:
        """A veth pair between hosts ``a`` and ``b`` with an address on each end; its two names."""
        self._links += 1
        va, vb = f"v{self._tag}{self._links}a", f"v{self._tag}{self._links}b"
        _ip("link", "add", va, "netns", self.ns[a], "type", "veth", "peer", "name", vb, "netns", self.ns[b])
        _ip("-n", self.ns[a], "addr", "add", f"{addr_a}/{prefix}", "dev", va)
        _ip("-n", self.ns[b], "addr", "add", f"{addr_b}/{prefix}", "dev", vb)
        _ip("-n", self.ns[a], "link", "set", va, "up")
        _ip("-n", self.ns[b], "link", "set", vb, "up")
        return va, vb

    def set_link(self, host: str, dev: str, up: bool) -> None:
        """Bring ``host``'s end of a link down (a partition) or up again."""
        _ip("-n", self.ns[host], "link", "set", dev, "up" if up else "down")

    def route(self, host: str, dest: str, via: str) -> None:
        """A route on ``host`` to ``dest`` (CIDR) through ``via``."""
        _ip("-n", self.ns[host], "route", "add", dest, "via", via)

    def command(self, host: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.ns[host], *argv]

    def spawn(
        self, host: str, teleop_args: list[str], cwd: Path = ROOT, env: dict[str, str] | None = None
    ) -> subprocess.Popen[str]:
        """Start ``teleop <args>`` inside ``host`` (stations under SCHED_FIFO, as in services.testbed.rig),
        with ``env`` added to this process's environment."""
        from .rig import REALTIME

        if REALTIME and teleop_args[:1] in (["master"], ["slave"]) and "--rt-priority" not in teleop_args:
            teleop_args = [*teleop_args, "--rt-priority", "50"]
        p = subprocess.Popen(
            self.command(host, [sys.executable, "-m", "services.cli", *teleop_args]),
            cwd=cwd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, **env} if env else None,
        )
        self.procs.append(p)
        return p

    def wait_listening(self, host: str, port: int, timeout: float = 30.0) -> None:
        """Until something in ``host`` listens on TCP ``port``."""
        import time

        end = time.monotonic() + timeout
        while time.monotonic() < end:
            out = subprocess.run(self.command(host, ["ss", "-ltnH"]), capture_output=True, text=True).stdout
            if any(line.split()[3].endswith(f":{port}") for line in out.splitlines() if len(line.split()) > 3):
                return
            time.sleep(0.1)
        raise TimeoutError(f"nothing listens on port {port} in {host} after {timeout} s")

    def run(
        self, host: str, argv: list[str], timeout: float = 120.0, cwd: Path = ROOT
    ) -> subprocess.CompletedProcess[str]:
        """Run a Python module's command line inside ``host`` to completion."""
        return subprocess.run(
            self.command(host, [sys.executable, *argv]), cwd=cwd, capture_output=True, text=True, timeout=timeout
        )

    def close(self) -> None:
        from services.demo import stop_all

        stop_all(self.procs)  # type: ignore[arg-type]
        self.procs.clear()
        for ns in self.ns.values():
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
