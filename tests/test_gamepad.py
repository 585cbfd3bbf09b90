"""The operator's hand from a gamepad, through the browser's Gamepad API (web_ui/gamepad.py), in a
real headless Chromium against real stations. Chromium has no pad here: the test gives the page one
(``navigator.getGamepads``) and moves its stick and dead-man button, as a device would."""

from __future__ import annotations

import math
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from protocol.client import ask
from services.testbed.browser import CHROMIUM
from services.testbed.rig import PATIENCE, wait_until

pytestmark = [pytest.mark.network, pytest.mark.browser]

playwright = pytest.importorskip("playwright.sync_api", reason="the PyPI playwright package is not installed")
if not Path(CHROMIUM).exists():
    pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium)", allow_module_level=True)

from tests.test_dashboard import dashboard_page  # noqa: E402

FAKE_PAD = """
window.__rumbles = 0;
window.__pad = {id: "test pad", connected: true, axes: [0.5, 0.0], buttons: [{pressed: true, value: 1}],
  vibrationActuator: {playEffect: () => { window.__rumbles += 1; return Promise.resolve("complete"); }}};
navigator.getGamepads = () => [window.__pad];
"""


def get(url: str, headers: dict[str, str]) -> tuple[int, str]:
    req = urllib.request.Request(url, headers=headers)
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as err:
        return err.code, err.read().decode()


def test_the_page_arms_a_gamepad_moves_the_hand_while_its_dead_man_is_held_and_the_page_disarms() -> None:
    with dashboard_page(1000, arm=False) as (rig, s, page):
        base = page.url.rstrip("/")
        angle = lambda: math.degrees(ask(s, rig.name, "master", "status").data["theta_rad"])  # noqa: E731
        page.get_by_text("arming: DISARMED (started disarmed)").wait_for(timeout=PATIENCE * 20_000)
        page.get_by_role("tab", name="Control").click()
        page.get_by_role("button", name="Arm", exact=True).click()
        page.get_by_text("armed in ").wait_for(timeout=PATIENCE * 30_000)  # the reply, under the button
        page.get_by_text("arming: ARMED").wait_for(timeout=PATIENCE * 20_000)
        assert {ask(s, rig.name, x, "status").data["arming"] for x in ("master", "slave")} == {"armed"}
        # hostile requests first: each refused, nothing moves
        for headers, query, code in (
            ({}, "angle_deg=20", 403),  # not the gamepad page (another page's no-cors fetch)
            ({"X-Teleop-Gamepad": "1", "Origin": "http://evil.example"}, "angle_deg=20", 403),
            ({"X-Teleop-Gamepad": "1", "Sec-Fetch-Site": "cross-site"}, "angle_deg=20", 403),
            ({"X-Teleop-Gamepad": "1"}, "angle_deg=1e9", 400),
            ({"X-Teleop-Gamepad": "1"}, "angle_deg=nan", 400),
            ({"X-Teleop-Gamepad": "1"}, "angle_deg=20&x=1", 400),
            ({"X-Teleop-Gamepad": "1"}, "angle_deg=" + "9" * 40, 400),
        ):
            status, body = get(f"{base}/gamepad/hand?{query}", headers)
            assert status == code, (headers, query, status, body)
        time.sleep(1.0)
        assert abs(angle()) < 1.0
        pad = page.context.browser.new_page()
        pad.add_init_script(FAKE_PAD)
        pad.goto(f"{base}/gamepad")
        pad.get_by_text("dead-man held: hand 22.5 deg").wait_for(timeout=PATIENCE * 20_000)
        wait_until(lambda: angle() > 5.0, 20.0, 0.2, "the master to follow the pad's hand")
        # the soft wall of manual is in reach: the slave touches it and the operator is shown the force
        wait_until(lambda: pad.evaluate("window.__rumbles") > 0, 20.0, 0.2, "a rumble")
        shown = pad.inner_text("#tau")
        rumbles = pad.evaluate("window.__rumbles")
        print(f"pad hand 22.5 deg: master at {angle():.1f} deg, reflected {shown}, rumbles {rumbles}")
        assert float(shown.split()[0]) != 0.0
        held = angle()
        pad.evaluate("window.__pad.buttons[0].pressed = false; window.__pad.axes[0] = -1.0")
        pad.get_by_text("dead-man released: holding").wait_for(timeout=PATIENCE * 10_000)
        time.sleep(2.0)
        print(f"released and the stick at -1: master {angle():.1f} deg (was {held:.1f})")
        assert abs(angle() - held) < 2.0  # released: the stick moves nothing
        page.get_by_role("button", name="Disarm", exact=True).click()
        wait_until(lambda: "arming: DISARMED (" in page.inner_text("body"), 20.0, 0.3, "the page to show both disarmed")
        whys = {ask(s, rig.name, x, "status").data["arming_why"] for x in ("master", "slave")}
        assert "disarm requested (the dashboard's Disarm)" in whys, whys  # (the other may have followed its peer)
        assert {ask(s, rig.name, x, "status").data["arming"] for x in ("master", "slave")} == {"disarmed"}
