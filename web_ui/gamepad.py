"""The operator without a physical master: a gamepad (or a 3D mouse the browser sees as one) moves
the simulated operator's hand, through the browser's Gamepad API.

``/gamepad`` on the dashboard's port is a small page of its own (viser's page runs no script of
ours): while the dead-man button is held it reads one axis, maps it to the hand's intended angle
(−1..1 → ±``HAND_RANGE_DEG``) and sends it at most 20 times a second as ``GET /gamepad/hand?angle_deg=X``
with the header ``X-Teleop-Gamepad: 1``; it shows the torque the channel reflects to the operator
and plays it as a rumble where the device has one. Released, nothing is sent and the hand stays
where it was.

The requests are hostile until bounded: the page's own origin only (the header makes a request of
another page a CORS preflight, which is refused, and ``Origin``/``Sec-Fetch-Site`` are checked when a
browser sends them), the angle a finite number inside the hand's range, nothing else in the query.
"""

from __future__ import annotations

import json
import math
import urllib.parse
from collections.abc import Callable
from typing import Any

from protocol.messages import HAND_RANGE_DEG

HEADER = "X-Teleop-Gamepad"
PAGE_PATH = "/gamepad"
HAND_PATH = "/gamepad/hand"


def parse_hand(query: str) -> float:
    """``angle_deg=X`` -> X; ValueError saying why for anything else."""
    try:
        q = urllib.parse.parse_qs(query, strict_parsing=True, max_num_fields=2)
    except ValueError:
        raise ValueError("the query must be angle_deg=<number>") from None
    if set(q) != {"angle_deg"} or len(q["angle_deg"]) != 1 or len(q["angle_deg"][0]) > 32:
        raise ValueError("the query must be angle_deg=<number>")
    try:
        angle = float(q["angle_deg"][0])
    except ValueError:
        raise ValueError("angle_deg is not a number") from None
    if not math.isfinite(angle) or not -HAND_RANGE_DEG <= angle <= HAND_RANGE_DEG:
        raise ValueError(f"angle_deg must be in [-{HAND_RANGE_DEG:g}, {HAND_RANGE_DEG:g}]")
    return angle


def same_origin(headers: Any, origins: set[str]) -> bool:
    """The request comes from one of the dashboard's own pages (as far as the browser says)."""
    if headers.get(HEADER) != "1":
        return False
    origin = headers.get("Origin")
    if origin is not None and origin.rstrip("/").lower() not in origins:
        return False
    return headers.get("Sec-Fetch-Site") in (None, "same-origin")


def handle(
    path: str, headers: Any, origins: set[str], move: Callable[[float], bool], feel: Callable[[], dict[str, float]]
) -> tuple[int, str, bytes] | None:
    """(status, content type, body) for a gamepad route, None for any other path. ``move(angle)``
    hands the angle on (False: busy, try later); ``feel()`` is what the operator is shown."""
    route, _, query = path.partition("?")
    if route == PAGE_PATH:
        return 200, "text/html; charset=utf-8", PAGE.encode()
    if route != HAND_PATH:
        return None
    if not same_origin(headers, origins):
        return 403, "text/plain", b"the gamepad page of this dashboard only\n"
    try:
        angle = parse_hand(query)
    except ValueError as err:
        return 400, "application/json", json.dumps({"ok": False, "error": str(err)}).encode()
    accepted = move(angle)
    return 200, "application/json", json.dumps({"ok": accepted, "angle_deg": angle, **feel()}).encode()


PAGE = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>teleop: gamepad hand</title>
<style>body{{font:16px sans-serif;margin:2em}} #bar{{height:24px;background:#d62728;width:0}}
#box{{width:400px;border:1px solid #888}}</style></head>
<body>
<h2>Operator's hand from a gamepad</h2>
<p>Start the <b>manual</b> scenario and arm the stations (dashboard or <code>teleop arm</code>). Hold
<b>button 0</b> (the dead-man: A / cross) and move <b>axis 0</b> (left stick, left-right): the hand's
intended angle follows, ±{HAND_RANGE_DEG:g}°. Released, the hand stays where it was.</p>
<p id="pad">no gamepad seen yet: press a button on it</p>
<p id="state">–</p>
<p>reflected torque (what the operator is shown): <span id="tau">–</span></p>
<div id="box"><div id="bar"></div></div>
<script>
"use strict";
const RANGE = {HAND_RANGE_DEG};
let busy = false, last = 0;
function pad() {{
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  for (const p of pads) if (p) return p;
  return null;
}}
async function tick() {{
  const p = pad();
  if (!p) {{ return; }}
  document.getElementById("pad").textContent = "gamepad: " + p.id;
  const held = p.buttons.length > 0 && p.buttons[0].pressed;
  const axis = p.axes.length > 0 ? Math.max(-1, Math.min(1, p.axes[0])) : 0;
  const angle = Math.round(axis * RANGE * 10) / 10;
  if (!held) {{ document.getElementById("state").textContent = "dead-man released: holding"; return; }}
  document.getElementById("state").textContent = "dead-man held: hand " + angle.toFixed(1) + " deg";
  const now = performance.now();
  if (busy || now - last < 50) return;
  busy = true; last = now;
  try {{
    const r = await fetch("{HAND_PATH}?angle_deg=" + angle, {{headers: {{"{HEADER}": "1"}}}});
    const d = await r.json();
    if (!d.ok) {{ document.getElementById("state").textContent = "refused: " + (d.error || "busy"); }}
    const tau = Number(d.reflected_nm || 0), max = Number(d.tau_max_nm || 1);
    document.getElementById("tau").textContent = tau.toFixed(3) + " N m";
    const share = Math.min(1, Math.abs(tau) / max);
    document.getElementById("bar").style.width = (share * 100).toFixed(0) + "%";
    if (p.vibrationActuator && share > 0.02) {{
      p.vibrationActuator.playEffect("dual-rumble", {{duration: 60, strongMagnitude: share, weakMagnitude: share}});
    }}
  }} catch (e) {{
    document.getElementById("state").textContent = "no answer from the dashboard: " + e;
  }} finally {{ busy = false; }}
}}
setInterval(tick, 20);
</script></body></html>
"""
