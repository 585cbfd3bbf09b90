"""The dashboard's effect on the stations' loops, and its bandwidth (``teleop bench dashboard``).

For 200 Hz and 1 kHz, with both stations running free space, measures the loops with the
dashboard closed, open in one headless Chromium, open in three, with one page reloading every 2 s,
and with the dashboard process SIGKILLed mid-window; and the WebSocket bytes each page received.
Prints, asserts nothing. Needs Debian's chromium and the playwright package.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from typing import Any

from bench.loop import print_table, timing
from protocol.client import ask
from services.testbed.browser import CHROMIUM, FLAGS
from services.testbed.rig import ROOT, free_port, http_ok, running_rig, wait_until


class Pages:
    """N headless pages on the dashboard, counting the WebSocket bytes they receive."""

    def __init__(self, pw: Any, port: int, n: int) -> None:
        self.browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)
        self.bytes = 0
        self.pages = []
        self.url = f"http://127.0.0.1:{port}/"
        for _ in range(n):
            page = self.browser.new_context(viewport={"width": 1400, "height": 900}).new_page()
            page.on("websocket", self._ws)
            page.goto(self.url)
            self.pages.append(page)

    def _ws(self, ws: Any) -> None:
        ws.on("framereceived", lambda payload: setattr(self, "bytes", self.bytes + len(payload)))

    def pump(self, seconds: float, reload_every: float = 0.0) -> None:
        """Keep the pages' event loops turning (Playwright's sync API needs the calls)."""
        end = time.monotonic() + seconds
        last = time.monotonic()
        while time.monotonic() < end:
            for p in self.pages:
                p.wait_for_timeout(100)
            if reload_every and time.monotonic() - last > reload_every:
                last = time.monotonic()
                self.pages[0].reload()

    def close(self) -> None:
        self.browser.close()


def main(quick: bool = False) -> int:
    from playwright.sync_api import sync_playwright

    print("# teleop bench dashboard: stations' loops with and without the dashboard\n")
    bandwidth = []
    normal = ("--rt-priority", "0")
    runs = (
        (200.0, 6.0 if quick else 20.0, normal),
        (1000.0, 4.0 if quick else 10.0, normal),
        (1000.0, 4.0 if quick else 10.0, ("--rt-priority", "50")),
    )
    for rate, secs, extra in runs:
        rows: list[dict[str, Any]] = []
        with running_rig("--rate-hz", str(rate), *extra) as (rig, s), sync_playwright() as pw:
            for side in ("slave", "master"):
                ask(s, rig.name, side, "scenario.start", {"name": "free-space"})
            time.sleep(1.0)

            def label(rs: list[dict[str, Any]], what: str) -> list[dict[str, Any]]:
                for r in rs:
                    r["side"] = f"{r['side']} · {what}"
                return rs

            print(f"{rate:g} Hz: dashboard closed ...", file=sys.stderr, flush=True)
            rows += label(timing(rig, s, rate, secs), "dashboard closed")
            port = free_port()
            dash = subprocess.Popen(
                [sys.executable, "-m", "services.cli", "dashboard", "--port", str(port), *rig.tool_args()],
                cwd=ROOT,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            try:
                wait_until(lambda port=port: http_ok(port), 30.0, 0.2, "dashboard")
                for n, reload_every, what in (
                    (1, 0.0, "1 browser"),
                    (3, 0.0, "3 browsers"),
                    (1, 2.0, "1 browser reloading every 2 s"),
                ):
                    print(f"{rate:g} Hz: {what} ...", file=sys.stderr, flush=True)
                    pages = Pages(pw, port, n)
                    pages.pump(3.0)  # connected and streaming
                    b0 = pages.bytes

                    def pump(t: float, pages: Pages = pages, every: float = reload_every) -> None:
                        pages.pump(t, every)

                    rows += label(timing(rig, s, rate, secs, pump), what)
                    if extra == normal:
                        bandwidth.append((rate, what, (pages.bytes - b0) / 1e3 / secs / n))
                    pages.close()
                print(f"{rate:g} Hz: dashboard SIGKILLed mid-window ...", file=sys.stderr, flush=True)
                pages = Pages(pw, port, 1)
                pages.pump(2.0)

                def kill_midway(t: float, pages: Pages = pages, pid: int = dash.pid) -> None:
                    pages.pump(t / 2)
                    os.kill(pid, signal.SIGKILL)
                    time.sleep(t / 2)

                rows += label(timing(rig, s, rate, secs, kill_midway), "dashboard SIGKILLed")
                pages.close()
            finally:
                if dash.poll() is None:
                    dash.kill()
                dash.wait()
        print_table(rows, f"{rate:g} Hz" + (", normal scheduling" if extra == normal else ", loop under SCHED_FIFO 50"))
    print("| rate | page | WebSocket to the browser (kB/s per page) |")
    print("|---|---|---:|")
    for rate, what, kbs in bandwidth:
        print(f"| {rate:g} Hz | {what} | {kbs:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main("--quick" in sys.argv))
