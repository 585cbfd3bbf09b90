"""The dashboard in a real headless Chromium, against real stations on loopback.

Needs Debian's chromium (``/usr/bin/chromium``, or $CHROMIUM) and the PyPI ``playwright`` package;
`.ci/run` installs both. Without them the tests skip and say why.
"""

from __future__ import annotations

import contextlib
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from protocol.client import ask
from services.testbed.browser import CHROMIUM, FLAGS
from services.testbed.rig import PATIENCE, ROOT, free_port, http_ok, running_rig, wait_until

pytestmark = [pytest.mark.network, pytest.mark.browser]

ARTIFACTS = ROOT / "out"

playwright = pytest.importorskip("playwright.sync_api", reason="the PyPI playwright package is not installed")
if not Path(CHROMIUM).exists():
    pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium)", allow_module_level=True)


def start_dashboard(rig, port: int) -> subprocess.Popen[str]:  # type: ignore[no-untyped-def]
    return subprocess.Popen(
        [sys.executable, "-m", "services.cli", "dashboard", "--port", str(port), *rig.tool_args()],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def slave_gain(session, rig, name: str) -> float:  # type: ignore[no-untyped-def]
    return {f["name"]: f["value"] for f in ask(session, rig.name, "slave", "gains.show").data["fields"]}[name]


@contextlib.contextmanager
def dashboard_page(
    width: int, height: int = 1000, *station_args: str, arm: bool = True
) -> Iterator[tuple[Any, Any, Any]]:
    """A running rig (``station_args`` to both stations; armed unless ``arm`` is false), its
    dashboard, and a headless Chromium page on it once the master is seen.

    Yields (rig, session, page); afterwards the dashboard must have stopped cleanly.
    """
    port = free_port()
    with running_rig(*station_args, arm=arm) as (rig, s):
        dash = start_dashboard(rig, port)
        try:
            with playwright.sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)
                page = browser.new_page(viewport={"width": width, "height": height})
                page.set_default_timeout(PATIENCE * 30_000)
                wait_until(lambda: http_ok(port), 30.0, 0.2, "dashboard HTTP")
                page.goto(f"http://127.0.0.1:{port}/")
                page.get_by_text("master online").wait_for(timeout=PATIENCE * 30_000)
                yield rig, s, page
                browser.close()
        finally:
            dash.terminate()
            out, _ = dash.communicate(timeout=15)
        assert dash.returncode == 0, out
        assert "Traceback" not in out, out


def test_dashboard_shows_data_and_steers_the_stations() -> None:
    with dashboard_page(1500) as (rig, s, page):
        page.get_by_text("slave online").wait_for(timeout=PATIENCE * 30_000)
        # plot data arrives: the loop line is filled from telemetry, the summary table too
        page.get_by_role("tab", name="Actuation & network").click()
        page.get_by_text("deadline misses: master").wait_for(timeout=PATIENCE * 20_000)
        assert "link trips: master " in page.inner_text("body")  # counts shown (a loaded CI may trip)
        page.get_by_role("tab", name="Summary").click()
        page.get_by_text("L2[e] (deg)").wait_for(timeout=PATIENCE * 20_000)  # the running-metrics table

        page.get_by_role("tab", name="Control").click()
        # the network inputs show what the stations run, whoever set it (here: as `teleop delay set`)
        for side in ("master", "slave"):
            assert ask(s, rig.name, side, "delay.set", {"s2m_s": 0.1, "jitter_s": 0.002}).ok
        s2m_box = page.get_by_label("s2m delay [ms]")
        wait_until(lambda: float(s2m_box.input_value() or "nan") == 100.0, 10.0, 0.2, "the page to show s2m 100 ms")
        # a delay through the page: one field changed, only it is sent (old code sent all four: changing
        # the jitter alone set both delays to the inputs' stale 0 ms)
        page.get_by_label("m2s delay [ms]").fill("40")
        page.get_by_role("button", name="Apply delay").click()
        page.get_by_text("delay applied").first.wait_for(timeout=PATIENCE * 10_000)
        for side in ("master", "slave"):
            d = ask(s, rig.name, side, "delay.show").data
            assert (d["m2s_s"], d["s2m_s"], d["jitter_s"], d["loss"]) == (0.04, 0.1, 0.002, 0.0), (side, d)

        # the coupling through the page: both stations switch together
        page.get_by_label("coupling", exact=True).click()
        page.get_by_role("option", name="tdpa").click()
        page.get_by_role("button", name="Switch coupling").click()
        page.get_by_text("coupling tdpa applied").first.wait_for(timeout=PATIENCE * 10_000)
        assert {ask(s, rig.name, side, "coupling.show").data["coupling"] for side in ("master", "slave")} == {"tdpa"}
        page.get_by_role("tab", name="Actuation & network").click()
        page.get_by_text("coupling energy [mJ]").wait_for(timeout=PATIENCE * 10_000)
        wait_until(lambda: "master tdpa · slave tdpa" in page.inner_text("body"), 10.0, 0.2, "the coupling line")
        page.get_by_role("tab", name="Control").click()

        # a slave gain through the page
        page.get_by_text("Slave gains", exact=True).click()
        page.get_by_text("controller.fntsmc", exact=True).last.click()
        box = page.get_by_label("lambda [1/s^(1-alpha)]").last
        box.fill("7")
        page.get_by_role("button", name="Apply slave gains").click()
        page.get_by_text("gains lambda=7 applied").wait_for(timeout=PATIENCE * 10_000)
        assert slave_gain(s, rig, "lambda") == 7.0

        # out of range: the page shows the rejection, the station keeps its value
        box.fill("-5")
        page.get_by_role("button", name="Apply slave gains").click()
        rejected = page.get_by_text("REJECTED")
        rejected.wait_for(timeout=PATIENCE * 10_000)
        assert "lambda" in page.inner_text("body").split("REJECTED", 1)[1][:200]
        # the answer is next to the control that asked (old code: at the top of the panel, out of view
        # with the gains folder open), just under the station's Apply button
        button = page.get_by_role("button", name="Apply slave gains").bounding_box()
        answer = rejected.bounding_box()
        assert button is not None and answer is not None
        print(f"the rejection {answer['y'] - button['y']:.0f} px under the Apply button")
        assert 0 < answer["y"] - button["y"] < 150, (button, answer)
        assert slave_gain(s, rig, "lambda") == 7.0
        wait_until(lambda: box.input_value() == "7", 5.0, 0.1, "the input to show the station's value")

        page.get_by_role("tab", name="Motion").click()
        time.sleep(1.0)
        ARTIFACTS.mkdir(exist_ok=True)
        shot = ARTIFACTS / "dashboard.png"
        page.screenshot(path=str(shot), full_page=True)
        print(f"screenshot: {shot}")
        assert shot.stat().st_size > 20_000


def listening_addresses(port: int) -> set[str]:
    """Local addresses with a TCP socket listening on ``port`` (from /proc/net/tcp and tcp6)."""
    out = set()
    for table, width in (("/proc/net/tcp", 8), ("/proc/net/tcp6", 32)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, hexport = local.split(":")
            if state == "0A" and int(hexport, 16) == port:  # 0A = LISTEN
                if width == 8:
                    out.add(".".join(str(int(addr[i : i + 2], 16)) for i in (6, 4, 2, 0)))
                else:
                    out.add("::" if set(addr) == {"0"} else addr)
    return out


def test_dashboard_binds_loopback_only_by_default() -> None:
    """With no --host the page listens on 127.0.0.1 only (no wildcard, no other address)."""
    if not Path("/proc/net/tcp").exists():
        pytest.skip("no /proc/net/tcp to read listening sockets from")
    port = free_port()
    with running_rig() as (rig, _):
        dash = start_dashboard(rig, port)
        try:
            wait_until(lambda: http_ok(port), 30.0, 0.2, "dashboard HTTP")
            assert listening_addresses(port) == {"127.0.0.1"}
        finally:
            dash.terminate()
            dash.communicate(timeout=15)


def test_dashboard_layout_shows_the_main_plots_and_the_running_scenario(tmp_path: Path) -> None:
    """At 1600x1000 the angle, error and torque plots are all on the first screen, and a scenario
    started from the CLI shows in the page with its remaining time (and in the selector).

    The contact run lasts 10 minutes here: at load 8 one read of the page took 25 s, and the 25 s
    scenario had ended before the page could be asked about it."""
    long = tmp_path / "long.toml"
    long.write_text("[scenarios]\ncontact_duration_s = 600\n", encoding="utf-8")
    with dashboard_page(1600, 1000, "--config", str(long)) as (rig, s, page):
        for side in ("master", "slave"):  # as `teleop scenario start contact-soft` does
            assert ask(s, rig.name, side, "scenario.start", {"name": "contact-soft"}).ok
        page.get_by_text("scenario: contact-soft").wait_for(timeout=PATIENCE * 30_000)
        # (the first refresh after the start may not have the remaining time yet)
        wait_until(lambda: "s left, then manual" in page.inner_text("body"), 30.0, 0.2, "the scenario's time left")
        boxes = {}
        for title in ("angles [deg]", "tracking errors [deg]", "torques [N m]"):
            plot = page.locator(".uplot", has=page.get_by_text(title, exact=True)).first
            plot.wait_for(timeout=PATIENCE * 10_000)
            boxes[title] = plot.bounding_box()
        print("plot boxes at 1600x1000:", boxes)
        for title, b in boxes.items():
            # the panel is docked at 720 px: the plots get about 700 px (measured 701), almost half the
            # screen, and the 3D view the rest
            assert b is not None and b["width"] >= 650, (title, b)
            assert 0 <= b["x"] and b["x"] + b["width"] <= 1600, (title, b)
            assert 0 <= b["y"] and b["y"] + b["height"] <= 1000, (title, b)
        page.get_by_role("tab", name="Control").click()
        selector = page.get_by_label("scenario", exact=True).first
        wait_until(
            lambda: selector.input_value() == "contact-soft", 30.0, 0.2, "the selector to show the running scenario"
        )
        ARTIFACTS.mkdir(exist_ok=True)
        page.get_by_role("tab", name="Motion").click()
        time.sleep(1.0)
        page.screenshot(path=str(ARTIFACTS / "dashboard-1600x1000.png"))


def _line_pixels(png: bytes, rgb: tuple[int, int, int], tol: int = 40) -> int:
    """Pixels of a screenshot within ``tol`` of a series' colour (its drawn line)."""
    import io

    import matplotlib.image as mpimg
    import numpy as np

    img = (mpimg.imread(io.BytesIO(png), format="png")[..., :3] * 255).astype(int)
    return int((np.abs(img - np.array(rgb)).max(axis=-1) <= tol).sum())


def test_free_space_angle_plot_draws_although_the_hand_intent_is_nan() -> None:
    """In free space no simulated hand exists: its intent is NaN. uPlot takes NaN as a number and
    blanked the whole angles plot with it; the page sends no NaN, and the angles of both arms are
    drawn (the intent adds no line of its colour)."""
    with dashboard_page(1600) as (rig, s, page):
        # a 5 s window, then more than 5 s of free space (as the page sees it): the intent is NaN in
        # the whole window
        page.get_by_label("window [s]").first.click()
        page.get_by_role("option", name="5", exact=True).click()
        plot = page.locator(".uplot", has=page.get_by_text("angles [deg]", exact=True)).first
        seen: list[tuple[int, int, int]] = []

        def start() -> None:
            for side in ("slave", "master"):
                assert ask(s, rig.name, side, "scenario.start", {"name": "free-space"}).ok

        def drawn_without_intent() -> bool:
            # polled: a loaded machine lags; a blank plot never passes. The 30 s scenario is started
            # again if it ran out before the page had shown 7 s of it.
            shown = re.search(r"scenario: free-space · (\d+) s left", page.inner_text("body"))
            if shown is None:
                if ask(s, rig.name, "master", "status").data.get("scenario") != "free-space":
                    start()
                return False
            if int(shown.group(1)) > 23:
                return False
            png = plot.screenshot()
            px = (
                _line_pixels(png, (0x1F, 0x77, 0xB4)),
                _line_pixels(png, (0xD6, 0x27, 0x28)),
                _line_pixels(png, (0x2C, 0xA0, 0x2C)),
            )
            seen.append(px)
            return px[0] > 300 and px[1] > 300 and px[2] < 100

        start()
        try:
            wait_until(drawn_without_intent, 30.0, 0.5, "both arms drawn and no intent line in the angles plot")
        finally:
            blue, red, green = seen[-1] if seen else (0, 0, 0)
            print(
                f"angles plot in free space: {blue} px of the theta_m line's colour, {red} of theta_s's, "
                f"{green} of the hand intent's"
            )
        assert blue > 300 and red > 300, (blue, red)  # drawn curves (a blank plot has only its legend's markers)
        assert green < 100, green  # its legend marker only: no intent line
