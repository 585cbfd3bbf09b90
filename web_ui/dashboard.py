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
import viser.uplot as uplot

from bilateral.metrics import RunningErrors
from protocol import keys
from protocol.client import ask, online
from protocol.gains import FieldSpec
from protocol.messages import DecodeError, Telemetry

RAD2DEG = 180.0 / math.pi
SIDES = ("master", "slave")
SCENARIOS = ("free-space", "contact-soft", "contact-stiff", "manual")
WALLS = ("soft", "stiff", "soft-literal", "stiff-literal")
MAX_POINTS = 250  # per series and refresh: enough for a 10-30 s window, ~1/4 of the bandwidth of 1000
WALL_DEG = 5.0


class SideBuffer:
    """Rolling store of one station's telemetry rows on the dashboard's clock."""

    def __init__(self, seconds: float = 130.0, max_rate_hz: float = 1000.0) -> None:
        self.cap = int(seconds * max_rate_hz)
        self.data: dict[str, np.ndarray] = {}
        self.t = np.zeros(self.cap)
        self.n = 0  # rows written in total
        self.offsets: collections.deque[float] = collections.deque(maxlen=100)
        self.status: dict[str, Any] = {}
        self.last_arrival = 0.0

    def add(self, tm: Telemetry, arrival: float) -> None:
        t_s = tm.channels["t_s"].astype(np.float64)
        if t_s.size == 0:
            return
        self.offsets.append(arrival - float(t_s[-1]))
        offset = min(self.offsets)
        if not self.data:
            self.data = {k: np.full(self.cap, np.nan, dtype=np.float32) for k in tm.channels}
        k = t_s.size
        idx = (self.n + np.arange(k)) % self.cap
        self.t[idx] = t_s + offset
        for name, arr in tm.channels.items():
            if name in self.data:
                self.data[name][idx] = arr
        self.n += k
        self.status = tm.status
        self.last_arrival = arrival

    def window(self, t0: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Rows newer than ``t0``, oldest first."""
        m = min(self.n, self.cap)
        if m == 0:
            return np.zeros(0), {}
        start = self.n - m
        idx = (start + np.arange(m)) % self.cap
        t = self.t[idx]
        keep = t >= t0
        return t[keep], {k: v[idx][keep] for k, v in self.data.items()}


class RunningMetrics:
    """The paper's errors since the current scenario began: :class:`bilateral.metrics.RunningErrors`
    fed only the samples not seen yet, rendered as a table."""

    def __init__(self) -> None:
        self.errors = RunningErrors()
        self.reset("")

    def reset(self, scenario: str) -> None:
        self.scenario = scenario
        self.errors.reset()
        self.t_done = -math.inf

    def update(self, t: np.ndarray, th_d: np.ndarray, th_m: np.ndarray, th_s: np.ndarray) -> None:
        new = t > self.t_done
        if not new.any():
            return
        self.errors.add(th_d[new], th_m[new], th_s[new])
        self.t_done = float(t[new][-1])

    def table(self) -> str:
        if not self.errors.count:
            return "_no data yet_"
        v = self.errors.value()
        rows = ["| error | L2[e] (deg) | e_max (deg) |", "|---|---:|---:|"]
        for k, label in (("ms", "θm − θs"), ("ds", "θd − θs"), ("dm", "θd − θm")):
            rows.append(f"| {label} | {v[f'l2_{k}_deg']:.4f} | {v[f'emax_{k}_deg']:.4f} |")
        return "\n".join(rows)


def decimate(n: int) -> int:
    """Stride that keeps at most MAX_POINTS of ``n`` samples."""
    return max(1, int(math.ceil(n / MAX_POINTS)))


def rot_z(angle_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (wxyz) for a rotation about z."""
    return (math.cos(angle_rad / 2), 0.0, 0.0, math.sin(angle_rad / 2))


class Dashboard:
    """The dashboard process: Zenoh in, Viser out."""

    def __init__(self, session: Any, rig: str, host: str = "127.0.0.1", port: int = 8080,
                 refresh_hz: float = 10.0) -> None:
        self.session = session
        self.rig = rig
        self.refresh_hz = refresh_hz
        self.buffers = {s: SideBuffer() for s in SIDES}
        self._lock = threading.Lock()
        self.bad_telemetry = 0
        self.server = viser.ViserServer(host=host, port=port, label="bilateral teleoperation", verbose=False)
        self.host, self.port = host, port
        self.window_s = 10.0
        self.metrics = RunningMetrics()
        self.requests: queue.Queue[Callable[[], None] | None] = queue.Queue(maxsize=32)
        self.stop_event = threading.Event()
        self.alive: set[str] = set()
        self._hist: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=1200)  # loop rates
        self._build()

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
            self.buffers[tm.side].add(tm, arrival)

    # ----- the page -----
    def _build(self) -> None:
        gui = self.server.gui
        # The plots are what a user watches: a wide panel fixed beside the 3D view (not floating
        # over it), the three of motion and force on the first tab so they fit one screen.
        gui.configure_theme(control_layout="fixed", control_width="large", show_share_button=False)
        self.online_md = gui.add_markdown("**stations:** waiting for telemetry…")
        self.scenario_md = gui.add_markdown("**scenario:** –")
        self.reply_md = gui.add_markdown("")
        self.window_dd = gui.add_dropdown("window [s]", ("5", "10", "30", "60", "120"), initial_value="10")
        self.window_dd.on_update(lambda _: setattr(self, "window_s", float(self.window_dd.value)))
        tabs = gui.add_tab_group()
        with tabs.add_tab("Motion"):
            self.plots = {
                "angles": self._plot("angles [deg]", ("θd task", "hand intent", "θm", "θs"),
                                     ("#888888", "#2ca02c", "#1f77b4", "#d62728")),
                "errors": self._plot("tracking errors [deg]", ("θm − θs", "θd − θs"), ("#9467bd", "#ff7f0e")),
                "torques": self._plot("torques [N m]", ("τ̂md", "−τ̂sd", "τmd (true)", "−τsd (true)"),
                                      ("#1f77b4", "#d62728", "#aec7e8", "#ff9896")),
            }
            gui.add_markdown("θd is the master's task reference (the chirp in free space). In the contact "
                             "scenarios and in manual the operator's hand drives the master and θd stays 0: "
                             "watch *hand intent*, the angle the hand wants.")
        with tabs.add_tab("Actuation & network"):
            self.plots.update({
                "pressures": self._plot("pressures [bar]", ("ΔP master", "ΔP slave", "P1 m", "P2 m", "P1 s", "P2 s"),
                                        ("#1f77b4", "#d62728", "#9ecae1", "#c6dbef", "#fc9272", "#fcbba1")),
                "rtt": self._plot("round trip [ms]", ("RTT measured", "configured m2s + s2m"), ("#2ca02c", "#888888")),
                "loop": self._plot("loop", ("master rate [Hz]", "slave rate [Hz]"), ("#1f77b4", "#d62728")),
            })
            self.loop_md = gui.add_markdown("")
        with tabs.add_tab("Control"):
            with gui.add_folder("Scenario"):
                self.scn_dd = gui.add_dropdown("scenario", SCENARIOS, initial_value="manual")
                self.wall_dd = gui.add_dropdown("wall preset", WALLS, initial_value="soft")
                gui.add_button("Start scenario").on_click(lambda _: self._both(
                    "scenario.start", {"name": self.scn_dd.value, "wall": self.wall_dd.value}))
                gui.add_button("Stop scenario").on_click(lambda _: self._both("scenario.stop", {}))
                self.stop_btn = gui.add_button("STOP: both stations to safe state", color="red")
                self.stop_btn.on_click(lambda _: self._both("safe", {}))
            with gui.add_folder("Operator's hand (manual)"):
                self.hand = gui.add_slider("intended angle [deg]", min=-20.0, max=20.0, step=0.5, initial_value=0.0)
                self.hand.on_update(lambda _: self._hand(self.hand.value))
            with gui.add_folder("Network emulation"):
                self.m2s = gui.add_number("m2s delay [ms]", 0.0, step=1.0, hint="master → slave one-way")
                self.s2m = gui.add_number("s2m delay [ms]", 0.0, step=1.0, hint="slave → master one-way")
                self.jitter = gui.add_number("jitter [ms]", 0.0, step=0.5)
                self.loss = gui.add_number("loss [%]", 0.0, step=0.5)
                gui.add_button("Apply delay").on_click(lambda _: self._apply_delay())
            self.side_gui: dict[str, dict[str, Any]] = {}
            for side in SIDES:
                with gui.add_folder(f"{side.capitalize()} gains", expand_by_default=False):
                    law = gui.add_dropdown("controller", ("fntsmc", "tsmc", "pid"), initial_value="fntsmc")
                    obs = gui.add_dropdown("observer", ("afob", "ndo", "rtob"), initial_value="afob")
                    gui.add_button(f"Switch {side} laws").on_click(lambda _, s=side: self._select(s))
                    folder = gui.add_folder("gains")
                    apply = gui.add_button(f"Apply {side} gains")
                    apply.on_click(lambda _, s=side: self._apply_gains(s))
                    self.side_gui[side] = {"law": law, "obs": obs, "folder": folder, "fields": {}, "specs": {}}
        with tabs.add_tab("Summary"):
            self.summary_md = gui.add_markdown("_running L2 and e_max over the current scenario_")
        self._build_scene()

    def _plot(self, title: str, labels: tuple[str, ...], colors: tuple[str, ...]) -> Any:
        series = (uplot.Series(label="t [s]"), *[uplot.Series(label=lab, stroke=c, width=1.5)
                                                 for lab, c in zip(labels, colors)])
        empty = tuple(np.zeros(2, dtype=np.float32) for _ in range(len(labels) + 1))
        # padding: room above the top tick label, which uPlot otherwise clips
        return self.server.gui.add_uplot(data=empty, series=series, title=title, aspect=2.6, padding=(14, 8, 0, 0),
                                         scales={"x": uplot.Scale(time=False, auto=True)},
                                         legend=uplot.Legend(show=True))

    def _build_scene(self) -> None:
        sc = self.server.scene
        sc.set_up_direction("+y")
        # both arms (pulleys at x = -0.35 and +0.35, 0.2 m long) and the wall in frame
        self.server.initial_camera.position = (0.0, 0.08, 1.45)
        self.server.initial_camera.look_at = (0.0, 0.08, 0.0)
        self.arms = {}
        for side, x, color in (("master", -0.35, (60, 120, 220)), ("slave", 0.35, (220, 70, 60))):
            sc.add_cylinder(f"/{side}/pulley", radius=0.025 * 2, height=0.02, color=(90, 90, 90),
                            position=(x, 0.0, 0.0), wxyz=(math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0))
            frame = sc.add_frame(f"/{side}/joint", show_axes=False, position=(x, 0.0, 0.0))
            sc.add_box(f"/{side}/joint/link", color=color, dimensions=(0.2, 0.02, 0.02), position=(0.1, 0.0, 0.0))
            sc.add_label(f"/{side}/label", side, position=(x, -0.08, 0.0))
            self.arms[side] = frame
        w = math.radians(WALL_DEG)
        self.wall = sc.add_box("/slave/wall", color=(120, 120, 120), dimensions=(0.12, 0.005, 0.06),
                               position=(0.35 + 0.2 * math.cos(w) - 0.0, 0.2 * math.sin(w) + 0.01, 0.0),
                               wxyz=rot_z(w + math.pi / 2))
        self.hand_ctl = sc.add_transform_controls("/master/hand", scale=0.15, active_axes=(False, False, True),
                                                  disable_sliders=True, disable_axes=True,
                                                  position=(-0.35, 0.0, 0.0))
        self.hand_ctl.on_update(self._on_hand_drag)

    # ----- requests (never block the GUI thread) -----
    def _enqueue(self, job: Callable[[], None]) -> None:
        try:
            self.requests.put_nowait(job)
        except queue.Full:
            self.reply_md.content = "too many requests in flight; try again"

    def _show(self, replies: dict[str, Any], what: str) -> None:
        parts = []
        for side, r in replies.items():
            parts.append(f"**{side}**: {what} applied" if r.ok else f"**{side}**: REJECTED: {r.error}")
            if r.ok and isinstance(r.data, dict) and r.data.get("warning"):
                parts.append(f"**{side}**: {r.data['warning']}")
        self.reply_md.content = " · ".join(parts)

    def _both(self, op: str, args: dict[str, Any]) -> None:
        def job() -> None:
            self._show({s: ask(self.session, self.rig, s, op, args) for s in SIDES}, op)
            if op in ("scenario.start", "scenario.stop", "safe"):
                self.metrics.reset("")
        self._enqueue(job)

    def _hand(self, angle_deg: float) -> None:
        def job() -> None:
            r = ask(self.session, self.rig, "master", "hand", {"angle_deg": float(angle_deg)})
            if not r.ok:
                self._show({"master": r}, "hand")
        self._enqueue(job)

    def _on_hand_drag(self, _: Any) -> None:
        w, x, y, z = self.hand_ctl.wxyz
        angle = math.degrees(2 * math.atan2(z, w))
        angle = round(max(-20.0, min(20.0, angle)) * 2) / 2
        if angle != self.hand.value:
            self.hand.value = angle  # keep the slider in step with the handle
            self._hand(angle)

    def _apply_delay(self) -> None:
        args = {"m2s_ms": float(self.m2s.value), "s2m_ms": float(self.s2m.value),
                "jitter_ms": float(self.jitter.value), "loss": float(self.loss.value) / 100.0}

        def job() -> None:
            replies = {s: ask(self.session, self.rig, s, "delay.set", args) for s in SIDES}
            self._show(replies, "delay")
            shown = next((r.data for r in replies.values() if r.ok), None)
            if shown is None:  # rejected: put the station's values back in the inputs
                d = ask(self.session, self.rig, "master", "delay.show")
                shown = d.data if d.ok else None
            if shown:
                self.m2s.value, self.s2m.value = shown["m2s"], shown["s2m"]
                self.jitter.value, self.loss.value = shown["jitter"], shown["loss"] * 100.0
        self._enqueue(job)

    def _select(self, side: str) -> None:
        g = self.side_gui[side]
        args = {"controller": g["law"].value, "observer": g["obs"].value}
        self._enqueue(lambda: self._show({side: ask(self.session, self.rig, side, "select", args)}, "laws"))

    def _apply_gains(self, side: str) -> None:
        g = self.side_gui[side]
        values = {name: float(h.value) for name, h in g["fields"].items() if float(h.value) != g["specs"][name].value}

        def job() -> None:
            if not values:
                self.reply_md.content = f"**{side}**: no gain changed"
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
        g = self.side_gui[side]
        specs = [FieldSpec.from_wire(f) for f in r.data["fields"]]
        g["law"].value, g["obs"].value = r.data["controller"], r.data["observer"]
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
                self.reply_md.content = f"request failed: {err}"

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
        self.online_md.content = "**stations:** " + " · ".join(lines)
        self._show_scenario(st_m)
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
            self._set("torques", x_m[::k], m["tau_hat_nm"][::k], -tau_sd_on_m[::k], m["tau_ext_nm"][::k],
                              -tau_sd_true[::k])
            p1s = np.interp(tm, ts, s["p1_bar"]) if ts.size >= 2 else np.full(tm.shape, np.nan)
            p2s = np.interp(tm, ts, s["p2_bar"]) if ts.size >= 2 else np.full(tm.shape, np.nan)
            dps = np.interp(tm, ts, s["delta_p_bar"]) if ts.size >= 2 else np.full(tm.shape, np.nan)
            self._set("pressures", x_m[::k], m["delta_p_bar"][::k], dps[::k], m["p1_bar"][::k],
                              m["p2_bar"][::k], p1s[::k], p2s[::k])
            cfg = st_m.get("delay_ms", {})
            conf = np.full(x_m[::k].shape, cfg.get("m2s", np.nan) + cfg.get("s2m", np.nan), dtype=np.float32)
            self._set("rtt", x_m[::k], m["rtt_s"][::k] * 1e3, conf)
            self.metrics_update(st_m, tm, th_d, th_m, th_s_on_m)
            self._move_arms(float(th_m[-1]), float(s["theta_rad"][-1]) if ts.size else 0.0,
                            float(m["tau_hat_nm"][-1]), float(s["tau_hat_nm"][-1]) if ts.size else 0.0,
                            float(m["tau_ext_nm"][-1]), float(s["tau_ext_nm"][-1]) if ts.size else 0.0)
        self._loop_history(now, st_m, st_s)

    def _show_scenario(self, st: dict[str, Any]) -> None:
        """The running scenario (whoever started it) and its remaining time; the selector follows it."""
        name = st.get("scenario")
        if not name:
            return
        left = st.get("scenario_remaining_s")
        wall = f", wall {st['wall']}" if st.get("wall") and name != "free-space" else ""
        when = (f"{max(float(left), 0.0):.0f} s left, then manual (hold home)" if isinstance(left, (int, float))
                else "runs until stopped")
        self.scenario_md.content = f"**scenario: {name}**{wall} · {when}"
        if name != getattr(self, "_shown_scenario", None):
            self._shown_scenario = name
            if name in SCENARIOS:
                self.scn_dd.value = name

    def _set(self, name: str, x: np.ndarray, *ys: np.ndarray) -> None:
        self.plots[name].data = (np.asarray(x, dtype=np.float32), *[np.asarray(y, dtype=np.float32) for y in ys])

    def metrics_update(self, st: dict[str, Any], t: np.ndarray, th_d: np.ndarray, th_m: np.ndarray,
                       th_s: np.ndarray) -> None:
        scn = str(st.get("scenario", ""))
        if scn != self.metrics.scenario:
            self.metrics.reset(scn)
            self.metrics.t_done = time.monotonic() - float(st.get("scenario_time_s", 0.0))
        self.metrics.update(t, th_d, th_m, th_s)
        self.summary_md.content = (f"**scenario {scn or '–'}** ({st.get('scenario_time_s', 0.0):.1f} s, "
                                   f"{st.get('controller', '?')}+{st.get('observer', '?')})\n\n" + self.metrics.table())

    def _loop_history(self, now: float, st_m: dict[str, Any], st_s: dict[str, Any]) -> None:
        self._hist.append((now, float(st_m.get("rate_hz", np.nan) or np.nan), float(st_s.get("rate_hz", np.nan) or np.nan)))
        h = np.array([r for r in self._hist if r[0] >= now - self.window_s], dtype=np.float64)
        if h.shape[0] >= 2:
            self._set("loop", (h[:, 0] - now), h[:, 1], h[:, 2])
        self.loop_md.content = (
            f"deadline misses: master {st_m.get('deadline_misses', '–')}, slave {st_s.get('deadline_misses', '–')} · "
            f"RTT {st_m.get('rtt_ms') or float('nan'):.1f} ms · sample drops: master "
            f"{sum((st_m.get('sample_drops') or {}).values())}, slave {sum((st_s.get('sample_drops') or {}).values())}"
            f" · link trips: master {st_m.get('link_trips', '–')}, slave {st_s.get('link_trips', '–')}"
            + (f" · undecodable telemetry: {self.bad_telemetry}" if self.bad_telemetry else ""))

    def _move_arms(self, th_m: float, th_s: float, tau_md_hat: float, tau_sd_hat: float,
                   tau_md: float, tau_sd: float) -> None:
        self.arms["master"].wxyz = rot_z(th_m)
        self.arms["slave"].wxyz = rot_z(th_s)
        pts, cols = [], []
        for x, th, taus in ((-0.35, th_m, ((tau_md_hat, (30, 30, 200)), (tau_md, (150, 150, 255)))),
                            (0.35, th_s, ((tau_sd_hat, (200, 30, 30)), (tau_sd, (255, 150, 150))))):
            tip = np.array([x + 0.2 * math.cos(th), 0.2 * math.sin(th), 0.0])
            tangent = np.array([-math.sin(th), math.cos(th), 0.0])
            for i, (tau, c) in enumerate(taus):
                if not math.isfinite(tau):
                    continue
                base = tip + np.array([0.0, 0.0, 0.02 * i])
                # tau_d is the load: the arrow shows the torque acting on the arm, -tau_d
                pts.append([base, base - tangent * 0.15 * tau])
                cols.append(c)
        # Viser re-sends an arrow set as a new node, so redraw only when a torque moved visibly
        # (10 mN m) and at most 5 times a second.
        key = tuple(round(v, 2) for v in (th_m, th_s, tau_md_hat, tau_sd_hat, tau_md, tau_sd) if math.isfinite(v))
        now = time.monotonic()
        if key == getattr(self, "_arrow_key", None) or now - getattr(self, "_arrow_t", 0.0) < 0.2:
            return
        self._arrow_key, self._arrow_t = key, now
        if pts:
            self.arrows_handle = self.server.scene.add_arrows(
                "/torques", np.array(pts, dtype=np.float32), np.array(cols, dtype=np.uint8),
                shaft_radius=0.004, head_radius=0.01, head_length=0.02)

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
                    self.reply_md.content = f"refresh failed: {err}"
                next_t += period
                self.stop_event.wait(max(0.0, next_t - time.monotonic()))
        finally:
            sub.undeclare()
            try:
                self.requests.put_nowait(None)
            except queue.Full:
                pass
            self.server.stop()
