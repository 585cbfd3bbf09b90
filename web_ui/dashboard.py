"""The live dashboard: one browser page to watch the teleoperation and steer it (Viser).

It is its own process and only *subscribes* to telemetry and *sends* control requests, so closing,
reloading or overloading it cannot disturb a control loop: the stations never wait for it.

Threads:
* Zenoh callbacks append telemetry batches to per-side ring buffers (under a lock);
* the refresh loop (main thread, 10 Hz) decimates the rolling window to at most 250 points per
  series, sends float32 arrays to the uPlot charts, moves the 3D arms and updates the summary;
* GUI callbacks (Viser's threads) never block: they queue a request for the request worker,
  which sends it to the station(s), waits for the reply and shows it in the page.

Time axis: each station's telemetry is stamped with its own clock. The dashboard maps each side
onto its own clock with the smallest (arrival - stamp) offset seen recently, which is the clock
offset plus the lowest transport latency, so master and slave line up without synchronised clocks.
"""

from __future__ import annotations

import collections
import math
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from bilateral.controllers import CONTROLLERS
from bilateral.observers import OBSERVERS
from protocol import keys
from protocol.client import ask, disagreements, online, switch_coupling
from protocol.gains import FieldSpec
from protocol.keys import SIDES
from protocol.messages import DecodeError, Telemetry
from web_ui.buffers import RunningMetrics, SideBuffer, decimate, plottable
from web_ui.page import SCENARIOS, Page
from web_ui.scene import Scene

RAD2DEG = 180.0 / math.pi
class Dashboard:
    """The dashboard process: Zenoh in, Viser out."""

    def __init__(self, session: Any, rig: str, host: str = "127.0.0.1", port: int = 8080,
                 refresh_hz: float = 10.0) -> None:
        self.session = session
        self.rig = rig
        self.refresh_hz = refresh_hz
        self.buffers = {s: SideBuffer() for s in SIDES}
        self._lock = threading.Lock()
        self.bad_telemetry = 0  # telemetry batches dropped (undecodable, or not placeable in time)
        self.bad_replies = 0  # station replies that did not validate
        self.server = viser.ViserServer(host=host, port=port, label="bilateral teleoperation", verbose=False)
        self.host, self.port = host, port
        self.window_s = 10.0
        self.metrics = RunningMetrics()
        self.requests: queue.Queue[Callable[[], None] | None] = queue.Queue(maxsize=32)
        self.stop_event = threading.Event()
        self.alive: set[str] = set()
        self._hist: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=1200)  # loop rates
        self.page = Page(self.server, self)
        self.scene = Scene(self.server, self._on_hand_drag)

    # ----- inputs -----
    def _on_telemetry(self, sample: Any) -> None:
        payload = sample.payload.to_bytes()
        arrival = time.monotonic()
        try:
            tm = Telemetry.decode(payload)
        except DecodeError:
            self.bad_telemetry += 1
            return
        with self._lock:
            stored = self.buffers[tm.side].add(tm, arrival)
        if not stored:
            self.bad_telemetry += 1

    # ----- the page -----
    # ----- requests (never block the GUI thread) -----
    def set_window(self, seconds: float) -> None:
        self.window_s = seconds

    def _enqueue(self, job: Callable[[], None]) -> None:
        try:
            self.requests.put_nowait(job)
        except queue.Full:
            self.page.reply_md.content = "too many requests in flight; try again"

    def _show(self, replies: dict[str, Any], what: str) -> None:
        parts = []
        for side, r in replies.items():
            parts.append(f"**{side}**: {what} applied" if r.ok else f"**{side}**: REJECTED: {r.error}")
            if r.ok and isinstance(r.data, dict) and r.data.get("warning"):
                parts.append(f"**{side}**: {r.data['warning']}")
        self.page.reply_md.content = " · ".join(parts)

    def both(self, op: str, args: dict[str, Any]) -> None:
        def job() -> None:
            self._show({s: ask(self.session, self.rig, s, op, args) for s in SIDES}, op)
            if op in ("scenario.start", "scenario.stop", "safe"):
                self.metrics.reset("")
        self._enqueue(job)

    def hand(self, angle_deg: float) -> None:
        def job() -> None:
            r = ask(self.session, self.rig, "master", "hand", {"angle_deg": float(angle_deg)})
            if not r.ok:
                self._show({"master": r}, "hand")
        self._enqueue(job)

    def _on_hand_drag(self, _: Any) -> None:
        w, x, y, z = self.scene.hand_ctl.wxyz
        angle = math.degrees(2 * math.atan2(z, w))
        angle = round(max(-20.0, min(20.0, angle)) * 2) / 2
        if angle != self.page.hand.value:
            self.page.hand.value = angle  # keep the slider in step with the handle
            self.hand(angle)

    def apply_delay(self) -> None:
        args = {"m2s_ms": float(self.page.m2s.value), "s2m_ms": float(self.page.s2m.value),
                "jitter_ms": float(self.page.jitter.value), "loss": float(self.page.loss.value) / 100.0}

        def job() -> None:
            replies = {s: ask(self.session, self.rig, s, "delay.set", args) for s in SIDES}
            self._show(replies, "delay")
            shown = next((r.data for r in replies.values() if r.ok), None)
            if shown is None:  # rejected: put the station's values back in the inputs
                d = ask(self.session, self.rig, "master", "delay.show")
                shown = d.data if d.ok else None
            if shown:
                self.page.m2s.value, self.page.s2m.value = shown["m2s"], shown["s2m"]
                self.page.jitter.value, self.page.loss.value = shown["jitter"], shown["loss"] * 100.0
        self._enqueue(job)

    def apply_coupling(self) -> None:
        kind = str(self.page.coupling_dd.value)
        params = {"wave.b_nms_rad": float(self.page.wave_b.value)} if kind == "wave" else {}

        def job() -> None:
            notes: list[str] = []
            self._show(switch_coupling(self.session, self.rig, kind, params, notes), f"coupling {kind}")
            if notes:
                self.page.reply_md.content += " · " + " · ".join(notes)
        self._enqueue(job)

    def select(self, side: str) -> None:
        g = self.page.side_gui[side]
        args = {"controller": g["law"].value, "observer": g["obs"].value}
        self._enqueue(lambda: self._show({side: ask(self.session, self.rig, side, "select", args)}, "laws"))

    def apply_gains(self, side: str) -> None:
        g = self.page.side_gui[side]
        values = {name: float(h.value) for name, h in g["fields"].items() if float(h.value) != g["specs"][name].value}

        def job() -> None:
            if not values:
                self.page.reply_md.content = f"**{side}**: no gain changed"
                return
            r = ask(self.session, self.rig, side, "gains.set", {"values": values})
            self._show({side: r}, "gains " + ", ".join(f"{k}={v:g}" for k, v in values.items()))
            self._load_gains(side)  # show what the station has now (the old values if rejected)
        self._enqueue(job)

    def _load_gains(self, side: str) -> bool:
        """Fetch a station's gain schema and values; build the inputs on first success."""
        r = ask(self.session, self.rig, side, "gains.show", timeout_s=1.0)
        if not r.ok:
            return False
        g = self.page.side_gui[side]
        try:  # a station's reply is validated like any message: a bad one is counted, never fatal
            fields, law, obs = r.data.get("fields"), r.data.get("controller"), r.data.get("observer")
            if not isinstance(fields, list) or law not in CONTROLLERS or obs not in OBSERVERS:
                raise ValueError("fields, controller or observer missing or unknown")
            specs = [FieldSpec.from_wire(f) for f in fields]
        except ValueError as err:
            self.bad_replies += 1
            self.page.reply_md.content = f"**{side}**: unreadable gains.show reply ({err}); retrying"
            return False
        g["law"].value, g["obs"].value = law, obs
        if not g["fields"]:
            groups: dict[str, Any] = {}
            with g["folder"]:
                for f in specs:
                    if f.group not in groups:
                        groups[f.group] = self.server.gui.add_folder(f.group, expand_by_default=False)
                    with groups[f.group]:
                        lo = "(" if f.lo_open else "["
                        hi = ")" if f.hi_open else "]"
                        g["fields"][f.name] = self.server.gui.add_number(
                            f.label(), f.value, hint=f"{f.doc}; allowed {lo}{f.lo:g}, {f.hi:g}{hi}")
        for f in specs:
            g["specs"][f.name] = f
            g["fields"][f.name].value = f.value
        return True

    def _request_worker(self) -> None:
        while True:
            job = self.requests.get()
            if job is None:
                return
            try:
                job()
            except Exception as err:  # one bad request must not end the worker
                self.page.reply_md.content = f"request failed: {err}"

    # ----- refresh -----
    def _refresh(self) -> None:
        now = time.monotonic()
        t0 = now - self.window_s
        with self._lock:
            tm, m = self.buffers["master"].window(t0)
            ts, s = self.buffers["slave"].window(t0)
            st_m = dict(self.buffers["master"].status)
            st_s = dict(self.buffers["slave"].status)
            fresh = {side: now - self.buffers[side].last_arrival < 1.0 for side in SIDES}
        lines = []
        for side in SIDES:
            up = side in self.alive and fresh[side]
            lines.append(f"{side} **{'online' if up else 'OFFLINE'}**")
        differ = disagreements({**st_m, "online": "master" in self.alive}, {**st_s, "online": "slave" in self.alive})
        self.page.online_md.content = "**stations:** " + " · ".join(lines) + "".join(
            f"\n\n⚠ **the stations disagree** on the {d}" for d in differ)
        self._show_scenario(st_m)
        self._show_coupling(st_m, st_s)
        x_m = (tm - now).astype(np.float32)
        if tm.size >= 2:
            k = decimate(tm.size)
            th_s_on_m = np.interp(tm, ts, s["theta_rad"]) if ts.size >= 2 else np.full(tm.shape, np.nan)
            tau_sd_on_m = np.interp(tm, ts, s["tau_hat_nm"]) if ts.size >= 2 else np.full(tm.shape, np.nan)
            tau_sd_true = np.interp(tm, ts, s["tau_ext_nm"]) if ts.size >= 2 else np.full(tm.shape, np.nan)
            th_d, th_m = m["theta_d_rad"], m["theta_rad"]
            intent = m["intent_rad"] if "intent_rad" in m else np.full(tm.shape, np.nan)
            self._set("angles", x_m[::k], th_d[::k] * RAD2DEG, intent[::k] * RAD2DEG, th_m[::k] * RAD2DEG,
                      th_s_on_m[::k] * RAD2DEG)
            self._set("errors", x_m[::k], (th_m - th_s_on_m)[::k] * RAD2DEG, (th_d - th_s_on_m)[::k] * RAD2DEG)
            self._set("torques", x_m[::k], m["tau_ext_nm"][::k], -tau_sd_true[::k], m["tau_hat_nm"][::k],
                      -tau_sd_on_m[::k])
            p1s = np.interp(tm, ts, s["p1_bar"]) if ts.size >= 2 else np.full(tm.shape, np.nan)
            p2s = np.interp(tm, ts, s["p2_bar"]) if ts.size >= 2 else np.full(tm.shape, np.nan)
            dps = np.interp(tm, ts, s["delta_p_bar"]) if ts.size >= 2 else np.full(tm.shape, np.nan)
            self._set("pressures", x_m[::k], m["delta_p_bar"][::k], dps[::k], m["p1_bar"][::k],
                              m["p2_bar"][::k], p1s[::k], p2s[::k])
            cfg = st_m.get("delay_ms", {})
            conf = np.full(x_m[::k].shape, cfg.get("m2s", np.nan) + cfg.get("s2m", np.nan), dtype=np.float32)
            self._set("rtt", x_m[::k], m["rtt_s"][::k] * 1e3, conf)
            e_w = np.interp(tm, ts, s["w_j"]) if ts.size >= 2 else np.full(tm.shape, np.nan)
            e_pc = np.interp(tm, ts, s["pc_j"]) if ts.size >= 2 else np.full(tm.shape, np.nan)
            self._set("energy", x_m[::k], m["w_j"][::k] * 1e3, e_w[::k] * 1e3, m["pc_j"][::k] * 1e3,
                      e_pc[::k] * 1e3)
            self.metrics_update(st_m, tm, th_d, th_m, th_s_on_m)
            self.scene.move(float(th_m[-1]), float(s["theta_rad"][-1]) if ts.size else 0.0,
                            float(m["tau_hat_nm"][-1]), float(s["tau_hat_nm"][-1]) if ts.size else 0.0,
                            float(m["tau_ext_nm"][-1]), float(s["tau_ext_nm"][-1]) if ts.size else 0.0)
        self._loop_history(now, st_m, st_s)

    def _show_coupling(self, st_m: dict[str, Any], st_s: dict[str, Any]) -> None:
        kinds = {side: st.get("coupling") for side, st in (("master", st_m), ("slave", st_s)) if st}
        if not kinds:
            return
        text = "**coupling:** " + " · ".join(f"{side} {k}" for side, k in kinds.items())
        if len(set(kinds.values())) > 1 or st_m.get("coupling_mismatch") or st_s.get("coupling_mismatch"):
            text += " · ⚠ **the stations run different couplings**"
        for side, st in (("master", st_m), ("slave", st_s)):
            if st.get("refused"):
                text += f"\n\n⚠ {side}: {st['refused']}"
        self.page.coupling_md.content = text
        k = st_m.get("coupling")
        if k and k != getattr(self, "_shown_coupling", None):
            self._shown_coupling = k
            self.page.coupling_dd.value = k

    def _show_scenario(self, st: dict[str, Any]) -> None:
        """The running scenario (whoever started it) and its remaining time; the selector follows it."""
        name = st.get("scenario")
        if not name:
            return
        left = st.get("scenario_remaining_s")
        wall = f", wall {st['wall']}" if st.get("wall") and name != "free-space" else ""
        when = (f"{max(float(left), 0.0):.0f} s left, then manual (hold home)" if isinstance(left, (int, float))
                else "runs until stopped")
        self.page.scenario_md.content = f"**scenario: {name}**{wall} · {when}"
        if name != getattr(self, "_shown_scenario", None):
            self._shown_scenario = name
            if name in SCENARIOS:
                self.page.scn_dd.value = name

    def _set(self, name: str, x: np.ndarray, *ys: np.ndarray) -> None:
        self.page.plots[name].data = (np.asarray(x, dtype=np.float32), *plottable(ys))

    def metrics_update(self, st: dict[str, Any], t: np.ndarray, th_d: np.ndarray, th_m: np.ndarray,
                       th_s: np.ndarray) -> None:
        scn = str(st.get("scenario", ""))
        if scn != self.metrics.scenario:
            self.metrics.reset(scn)
            self.metrics.t_done = time.monotonic() - float(st.get("scenario_time_s", 0.0))
        self.metrics.update(t, th_d, th_m, th_s)
        self.page.summary_md.content = (f"**scenario {scn or '–'}** ({st.get('scenario_time_s', 0.0):.1f} s, "
                                   f"{st.get('controller', '?')}+{st.get('observer', '?')})\n\n" + self.metrics.table())

    def _loop_history(self, now: float, st_m: dict[str, Any], st_s: dict[str, Any]) -> None:
        rates = (float(st.get("rate_hz", np.nan) or np.nan) for st in (st_m, st_s))
        self._hist.append((now, *rates))
        h = np.array([r for r in self._hist if r[0] >= now - self.window_s], dtype=np.float64)
        if h.shape[0] >= 2:
            self._set("loop", (h[:, 0] - now), h[:, 1], h[:, 2])
        self.page.loop_md.content = (
            f"deadline misses: master {st_m.get('deadline_misses', '–')}, slave {st_s.get('deadline_misses', '–')} · "
            f"RTT {st_m.get('rtt_ms') or float('nan'):.1f} ms · sample drops: master "
            f"{sum((st_m.get('sample_drops') or {}).values())}, slave {sum((st_s.get('sample_drops') or {}).values())}"
            f" · link trips: master {st_m.get('link_trips', '–')}, slave {st_s.get('link_trips', '–')}"
            + (f" · bad telemetry batches: {self.bad_telemetry}" if self.bad_telemetry else "")
            + (f" · bad replies: {self.bad_replies}" if self.bad_replies else ""))

    # ----- run -----
    def run(self) -> None:
        sub = self.session.declare_subscriber(keys.telemetry(self.rig), self._on_telemetry)
        worker = threading.Thread(target=self._request_worker, name="requests", daemon=True)
        worker.start()
        loaded = {s: False for s in SIDES}
        last_poll = 0.0
        try:
            period = 1.0 / self.refresh_hz
            next_t = time.monotonic()
            while not self.stop_event.is_set():
                now = time.monotonic()
                if now - last_poll > 1.0:
                    last_poll = now
                    self.alive = online(self.session, self.rig, timeout_s=0.3)
                    for side in SIDES:
                        if not loaded[side] and side in self.alive:
                            loaded[side] = self._load_gains(side)
                try:
                    self._refresh()
                except Exception as err:  # a refresh glitch must not end the dashboard
                    self.page.reply_md.content = f"refresh failed: {err}"
                next_t += period
                self.stop_event.wait(max(0.0, next_t - time.monotonic()))
        finally:
            sub.undeclare()
            try:
                self.requests.put_nowait(None)
            except queue.Full:
                pass
            self.server.stop()
