"""The dashboard treats the browser as untrusted (web_ui/guard.py), attacked as the adversarial run
did: a page of another origin, a client that sends what no page sends, forged station strings that
carry markup, telemetry with channel names outside the schema, two operators at once.

Real processes: stations on loopback, the dashboard, a headless Chromium, and a hostile client that
speaks viser's websocket protocol directly (tests/support/viser_client.py).
"""

from __future__ import annotations

import contextlib
import http.server
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import viser
import zenoh
from support import viser_client

from protocol import keys
from protocol.client import ask
from protocol.messages import Telemetry
from services.testbed.attacks import rss_mb
from services.testbed.browser import CHROMIUM, FLAGS
from services.testbed.rig import PATIENCE, ROOT, free_port, http_ok, running_rig, wait_until

pytestmark = [pytest.mark.network, pytest.mark.browser]

playwright = pytest.importorskip("playwright.sync_api", reason="the PyPI playwright package is not installed")
if not Path(CHROMIUM).exists():
    pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium)", allow_module_level=True)


@contextlib.contextmanager
def dashboard(*connect: str, rig: str) -> Iterator[tuple[int, subprocess.Popen[str]]]:
    port = free_port()
    args = [a for ep in connect for a in ("--connect", ep)]
    dash = subprocess.Popen(
        [sys.executable, "-m", "services.cli", "dashboard", "--port", str(port), "--rig", rig, *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        wait_until(lambda: http_ok(port), 30.0, 0.2, "dashboard HTTP")
        yield port, dash
    finally:
        dash.terminate()
        out, _ = dash.communicate(timeout=15)
        assert "Traceback" not in out, out


@contextlib.contextmanager
def chromium() -> Iterator[Any]:
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)
        try:
            yield browser
        finally:
            browser.close()


def scenario_of(s: Any, rig: str) -> set[str]:
    return {ask(s, rig, side, "status").data.get("scenario") for side in ("master", "slave")}


def test_another_origin_cannot_open_it_and_no_client_message_disables_stop() -> None:
    """Old code: a client claiming Origin http://evil.example set the m2s delay and started free
    space; one {"update_cb": []} to the STOP button made every viewer's STOP do nothing until the
    dashboard restarted; in Chromium a page of another origin received the GUI state (51 messages)."""
    with running_rig() as (rig, s), dashboard(*rig.tool_args()[3::2], rig=rig.name) as (port, _):
        own = f"http://127.0.0.1:{port}"
        for origin in ("http://evil.example", None, f"http://127.0.0.1:{port + 1}"):
            with pytest.raises(Exception) as refused:  # the handshake is refused: 403
                with viser_client.client(port, origin):
                    pass
            assert "403" in str(refused.value), refused.value
        # a page of another origin, in a real browser
        evil_port = free_port()
        page_html = (
            f"<script>window.got=0;window.wsDone=false;const ws=new WebSocket('ws://127.0.0.1:{port}',"
            f"['viser-v{viser.__version__}']);ws.onmessage=()=>{{window.got++}};"
            "ws.onclose=()=>{window.wsDone=true};ws.onerror=()=>{window.wsDone=true};</script>"
        )

        class Evil(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                self.send_response(200)
                self.send_header("Content-Type", "text/html")
                self.end_headers()
                self.wfile.write(page_html.encode())

            def log_message(self, *a: Any) -> None:
                pass

        httpd = http.server.HTTPServer(("127.0.0.1", evil_port), Evil)
        threading.Thread(target=httpd.serve_forever, daemon=True).start()
        try:
            with chromium() as browser:
                evil = browser.new_page()
                evil.set_default_timeout(PATIENCE * 30_000)
                evil.goto(f"http://127.0.0.1:{evil_port}/")
                evil.wait_for_function("window.wsDone === true", timeout=PATIENCE * 10_000)
                time.sleep(1.0)
                got = evil.evaluate("window.got")
                print(f"a page of another origin received {got} messages")
                assert got == 0

                # the dashboard's own origin gets in; a hostile client there tries to break STOP
                for side in ("master", "slave"):
                    assert ask(s, rig.name, side, "scenario.start", {"name": "free-space"}).ok
                with viser_client.client(port, own) as ws:
                    msgs = viser_client.gui_state(ws, 10.0, until="STOP")
                    stop = viser_client.find_button(msgs, "STOP")
                    for updates in (
                        {"update_cb": []},
                        {"sync_cb": None},
                        {"value": True, "update_cb": []},
                        {"label": "<b>x</b>"},
                        {"value": "x" * 10_000},
                    ):
                        viser_client.send(ws, {"type": "GuiUpdateMessage", "uuid": stop, "updates": updates})
                    viser_client.send(ws, {"type": "ShareUrlRequest"})  # would open a public tunnel
                    time.sleep(1.0)
                    assert scenario_of(s, rig.name) == {"free-space"}, "nothing it sent was applied"
                    viser_client.send(ws, {"type": "GuiUpdateMessage", "uuid": stop, "updates": {"value": True}})
                    wait_until(lambda: scenario_of(s, rig.name) == {"manual"}, 10.0, 0.2, "its own STOP to work")
                # and every other viewer's STOP works
                for side in ("master", "slave"):
                    assert ask(s, rig.name, side, "scenario.start", {"name": "free-space"}).ok
                page = browser.new_page()
                page.set_default_timeout(PATIENCE * 30_000)
                page.goto(own + "/")
                page.get_by_text("master online").wait_for(timeout=PATIENCE * 30_000)
                page.get_by_role("tab", name="Control").click()
                page.get_by_role("button", name="STOP: both stations to safe state").click()
                wait_until(lambda: scenario_of(s, rig.name) == {"manual"}, 10.0, 0.2, "the page's STOP to work")
                page.get_by_role("tab", name="Actuation & network").click()
                page.get_by_text("client messages dropped").wait_for(timeout=PATIENCE * 10_000)
                line = next(ln for ln in page.inner_text("body").splitlines() if "client messages dropped" in ln)
                print("the page's loop line:", line)
                wait_until(
                    lambda: "client messages dropped: 6" in page.inner_text("body"),
                    10.0,
                    0.3,
                    "the dropped messages to be counted",
                )
                wait_until(
                    lambda: "refused pages of other origins: 4" in page.inner_text("body"),
                    10.0,
                    0.3,
                    "the refused handshakes to be counted",
                )
        finally:
            httpd.shutdown()


def test_two_browsers_have_their_own_inputs() -> None:
    """Old code: two clients shared one set of inputs (12 of 15 racing rounds applied the other's value)."""
    with running_rig() as (rig, s), dashboard(*rig.tool_args()[3::2], rig=rig.name) as (port, _), chromium() as browser:
        a, b = browser.new_page(), browser.new_page()
        a.set_default_timeout(PATIENCE * 30_000)
        b.set_default_timeout(PATIENCE * 30_000)
        for page in (a, b):
            page.goto(f"http://127.0.0.1:{port}/")
            page.get_by_text("master online").wait_for(timeout=PATIENCE * 30_000)
            page.get_by_role("tab", name="Control").click()
        a.get_by_label("m2s delay [ms]").fill("123")
        b.get_by_label("m2s delay [ms]").fill("45")
        time.sleep(1.0)
        assert a.get_by_label("m2s delay [ms]").input_value() == "123"
        assert b.get_by_label("m2s delay [ms]").input_value() == "45"
        a.get_by_role("button", name="Apply delay").click()
        a.get_by_text("delay applied").first.wait_for(timeout=PATIENCE * 10_000)
        assert ask(s, rig.name, "slave", "delay.show").data["m2s_s"] == 0.123
        b.get_by_role("button", name="Apply delay").click()
        wait_until(lambda: ask(s, rig.name, "slave", "delay.show").data["m2s_s"] == 0.045, 10.0, 0.2, "b's own value")


def rogue_station(rig: str) -> tuple[Any, str, Any]:
    """A Zenoh peer that announces a master on ``rig``; (session, its endpoint, its token)."""
    zport = free_port()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{zport}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    return session, f"tcp/127.0.0.1:{zport}", session.liveliness().declare_token(keys.alive(rig, "master"))


def test_forged_station_strings_are_shown_as_text_and_unknown_channels_allocate_nothing() -> None:
    """Old code: an <iframe srcdoc> in a forged status ran script in the dashboard's page; each
    never-seen channel name allocated a 520 kB ring buffer (10 forged 3.3 kB messages: 86 -> 1385 MB)."""
    rig = "guard-" + uuid.uuid4().hex[:6]
    session, endpoint, token = rogue_station(rig)
    try:
        with dashboard(endpoint, rig=rig) as (port, dash), chromium() as browser:
            t = np.arange(10, dtype=np.float32) * 0.005
            status = {
                "scenario": "<img src=x onerror=\"document.title='pwned'\">",
                "refused": "<iframe srcdoc=\"<script>parent.document.title='pwned2'</script>\"></iframe>",
                "wall": "**bold** [link](javascript:alert(1))",
                "coupling": "<script>x</script>",
                "rtt_s": "not a number",
                "sample_drops": {"a": "b"},
            }
            page = browser.new_page()
            page.set_default_timeout(PATIENCE * 30_000)
            page.goto(f"http://127.0.0.1:{port}/")
            for k in range(60):
                session.put(
                    keys.telemetry(rig, "master"),
                    Telemetry(
                        "master", k, {"t_s": t + k * 0.05, "theta_rad": np.zeros(10, np.float32)}, status
                    ).encode(),
                )
                time.sleep(0.05)
            page.get_by_text("<img src=x", exact=False).first.wait_for(timeout=PATIENCE * 20_000)
            body = page.inner_text("body")
            print("scenario line as shown:", next(ln for ln in body.splitlines() if "scenario:" in ln))
            assert page.title() != "pwned" and "pwned" not in page.title()
            assert page.locator("iframe").count() == 0 and page.locator("img[src=x]").count() == 0
            # channels outside the schema: counted, never allocated
            rss0 = rss_mb(dash.pid)
            for k in range(10):
                names = {f"forged_{k}_{i:04d}": np.zeros(1, np.float32) for i in range(250)}
                session.put(
                    keys.telemetry(rig, "master"),
                    Telemetry("master", 100 + k, {"t_s": np.array([10.0 + k], np.float32), **names}, {}).encode(),
                )
                time.sleep(0.1)
            time.sleep(2.0)
            rss1 = rss_mb(dash.pid)
            print(f"dashboard RSS {rss0:.0f} MB before 10 batches of 250 unknown channels, {rss1:.0f} MB after")
            assert rss1 - rss0 < 60.0  # (old code: 10 x 250 x 520 kB = 1.3 GB; the rest is the page's own churn)
            assert dash.poll() is None
    finally:
        token.undeclare()
        session.close()
