"""The live dashboard: one browser page to watch the teleoperation and steer it (Viser).

It is its own process and only *subscribes* to telemetry and *sends* control requests, so closing,
reloading or overloading it cannot disturb a control loop: the stations never wait for it.

The browser is a client like any other (``web_ui/guard.py``): a page of another origin is refused
at the websocket handshake, a client may change nothing but its own controls' values, every
station string is shown as text (``web_ui.buffers.esc``), and only the schema's telemetry channels
are kept. Each browser has a page of its own (:class:`web_ui.page.Page`): its inputs, time window
and replies are its own, so two operators never send each other's values, and no client can touch
another's STOP.

Threads:
* Zenoh callbacks append telemetry batches to per-side ring buffers (under a lock);
* the refresh loop (main thread, 10 Hz) decimates the rolling window to at most 250 points per
  series, sends float32 arrays to every page's uPlot charts, moves the 3D arms and updates the
  summaries;
* GUI callbacks (Viser's threads) never block: they queue a request for the request worker,
  which sends it to the station(s), waits for the reply and shows it on the page that asked.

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
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from bilateral.controllers import CONTROLLERS
from bilateral.model import NominalParams
from bilateral.observers import OBSERVERS
from bilateral.scenarios import SCENARIOS
from protocol import keys
from protocol.client import Presence, arm, ask, disagreements, set_delay, switch_coupling
from protocol.gains import FieldSpec
from protocol.keys import SIDES
from protocol.messages import DecodeError, Telemetry
from web_ui import gamepad
from web_ui.buffers import RunningMetrics, SideBuffer, decimate, esc, plottable
from web_ui.guard import make_server
from web_ui.page import Page
from web_ui.scene import Scene

RAD2DEG = 180.0 / math.pi


def num(x: Any) -> float:
    """A status number as a float (anything else, a station's or a forger's, as NaN)."""
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else math.nan


def count(x: Any) -> int:
    """The sum of a status counter mapping (anything else counts 0)."""
    return int(sum(v for v in x.values() if isinstance(v, int))) if isinstance(x, dict) else 0


#: The network inputs: (the emulation's key, the page's input attribute, page units per SI unit).
DELAY_INPUTS = (("m2s_s", "m2s", 1e3), ("s2m_s", "s2m", 1e3), ("jitter_s", "jitter", 1e3), ("loss", "loss", 100.0))


def _same(a: float, b: float) -> bool:
    return math.isfinite(a) and math.isfinite(b) and abs(a - b) <= 1e-9 * max(1.0, abs(b))


def show_delay(page: Page, d: dict[str, Any], keep_edits: bool = False) -> None:
    """The page's network inputs from a station's emulation (seconds, loss a fraction), in ms and %;
    remembered, so that Apply sends only what the user changed. With ``keep_edits`` an input the
    user has typed into since it was last shown keeps what they typed (another page or the CLI
    changing the network does not wipe an edit in progress)."""
    was = page.shown_delay or {}
    shown = {key: num(d.get(key)) for key, _, _ in DELAY_INPUTS}
    for key, attr, scale in DELAY_INPUTS:
        box = getattr(page, attr)
        edited = keep_edits and key in was and not _same(float(box.value) / scale, was[key])
        if math.isfinite(shown[key]) and not edited:
            box.value = shown[key] * scale
    page.shown_delay = shown


def delay_changes(page: Page) -> dict[str, float]:
    """The inputs the user changed from what the stations run (SI), each one only."""
    out: dict[str, float] = {}
    for key, attr, scale in DELAY_INPUTS:
        typed = float(getattr(page, attr).value) / scale
        if not _same(typed, (page.shown_delay or {}).get(key, math.nan)):
            out[key] = typed
    return out


def arming_text(st_m: dict[str, Any], st_s: dict[str, Any]) -> str:
    """The arming state at the end of the stations' line: one word when both agree, each side's
    otherwise, and why when not armed."""
    states = {side: st.get("arming") for side, st in (("master", st_m), ("slave", st_s))}
    known = {side: v for side, v in states.items() if isinstance(v, str)}
    if not known:
        return ""
    if len(set(known.values())) == 1 and len(known) == 2:
        shown = f"**{esc(next(iter(known.values()))).upper()}**"
    else:
        shown = ", ".join(f"{side} **{esc(v).upper()}**" for side, v in known.items())
    why = next(
        (st.get("arming_why") for st in (st_s, st_m) if st.get("arming") != "armed" and st.get("arming_why")), None
    )
    return " · arming: " + shown + (f" ({esc(why)})" if isinstance(why, str) else "")


class Dashboard:
    """The dashboard process: Zenoh in, Viser out."""

    def __init__(
        self,
        session: Any,
        rig: str,
        host: str = "127.0.0.1",
        port: int = 8080,
        refresh_hz: float = 10.0,
        allow_origins: Iterable[str] = (),
    ) -> None:
        self.session = session
        self.rig = rig
        self.refresh_hz = refresh_hz
        self.buffers = {s: SideBuffer() for s in SIDES}
        self._lock = threading.Lock()
        self.bad_telemetry = 0  # telemetry batches dropped (undecodable, or not placeable in time)
        self.bad_replies = 0  # station replies that did not validate
        self._gamepad_angle: float | None = None  # the newest angle from /gamepad, not yet sent
        self._gamepad_lock = threading.Lock()
        self.server, self.guard = make_server(
            host,
            port,
            allow_origins,
            lambda path, headers, origins: gamepad.handle(path, headers, origins, self._gamepad_move, self._feel),
            label="bilateral teleoperation",
            verbose=False,
        )
        self.host, self.port = host, int(self.server.get_port())
        self.metrics = RunningMetrics()
        self.requests: queue.Queue[Callable[[], None] | None] = queue.Queue(maxsize=32)
        self.stop_event = threading.Event()
        self.alive: set[str] = set()
        self._hist: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=1200)  # loop rates
        self.pages: dict[int, Page] = {}
        self._pages_lock = threading.Lock()
        self.gain_specs: dict[str, list[FieldSpec]] = {}  # the newest gains.show of each side
        self.laws: dict[str, tuple[str, str]] = {}
        self.scene = Scene(self.server, self._on_hand_drag)
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)

    # ----- pages -----
    def _connect(self, client: Any) -> None:
        page = Page(client.gui, self, client.client_id)
        for side, specs in list(self.gain_specs.items()):
            page.build_gains(side, specs)
            law, obs = self.laws[side]
            page.sides[side].law.value, page.sides[side].obs.value = law, obs
        with self._lock:  # the network inputs start from what the stations run, not from zero
            delay = self.buffers["master"].status.get("delay_s")
        if isinstance(delay, dict):
            show_delay(page, delay)
        with self._pages_lock:
            self.pages[client.client_id] = page

    def _disconnect(self, client: Any) -> None:
        with self._pages_lock:
            self.pages.pop(client.client_id, None)

    def _all_pages(self) -> list[Page]:
        with self._pages_lock:
            return list(self.pages.values())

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

    # ----- requests (never block the GUI thread) -----
    def _enqueue(self, page: Page, job: Callable[[], None]) -> None:
        try:
            self.requests.put_nowait(job)
        except queue.Full:
            page.reply_md.content = "too many requests in flight; try again"

    def _show(self, page: Page, replies: dict[str, Any], what: str, where: Any = None) -> None:
        """The stations' answers, next to the control that asked (``where``; else the panel's top line)."""
        parts = []
        for side, r in replies.items():
            parts.append(f"**{side}**: {esc(what)} applied" if r.ok else f"**{side}**: REJECTED: {esc(r.error)}")
            if r.ok and isinstance(r.data, dict) and r.data.get("warning"):
                parts.append(f"**{side}**: {esc(r.data['warning'])}")
        (where if where is not None else page.reply_md).content = " · ".join(parts)

    def both(self, page: Page, op: str, args: dict[str, Any]) -> None:
        def job() -> None:
            self._show(page, {s: ask(self.session, self.rig, s, op, args) for s in SIDES}, op, page.scenario_reply)
            if op in ("scenario.start", "scenario.stop", "safe"):
                self.metrics.reset("")

        self._enqueue(page, job)

    def arm(self, page: Page) -> None:
        def job() -> None:
            page.arming_reply.content = "arming: the slave glides onto the master…"
            ok, line = arm(self.session, self.rig)
            page.arming_reply.content = esc(line) if ok else f"**NOT ARMED**: {esc(line)}"

        self._enqueue(page, job)

    def disarm(self, page: Page) -> None:
        def job() -> None:
            replies = {s: ask(self.session, self.rig, s, "disarm", {"why": "the dashboard's Disarm"}) for s in SIDES}
            self._show(page, replies, "disarm", page.arming_reply)

        self._enqueue(page, job)

    def hand(self, page: Page, angle_deg: float) -> None:
        def job() -> None:
            r = ask(self.session, self.rig, "master", "hand", {"angle_deg": float(angle_deg)})
            if not r.ok:
                self._show(page, {"master": r}, "hand", page.hand_reply)

        self._enqueue(page, job)

    def _gamepad_move(self, angle_deg: float) -> bool:
        """(Websocket server's thread) a gamepad's hand angle: the newest waits for the request
        worker; one job at a time, so a fast pad never fills the queue."""
        with self._gamepad_lock:
            pending = self._gamepad_angle is not None
            self._gamepad_angle = angle_deg
        if pending:
            return True

        def job() -> None:
            with self._gamepad_lock:
                angle, self._gamepad_angle = self._gamepad_angle, None
            if angle is not None:
                ask(self.session, self.rig, "master", "hand", {"angle_deg": angle})

        try:
            self.requests.put_nowait(job)
        except queue.Full:
            with self._gamepad_lock:
                self._gamepad_angle = None
            return False
        return True

    def _feel(self) -> dict[str, float]:
        """What the operator is shown now: the torque the channel reflects to the master."""
        with self._lock:
            tau = self.buffers["master"].latest("peer_tau_nm")
        return {"reflected_nm": tau if math.isfinite(tau) else 0.0, "tau_max_nm": NominalParams().tau_max_nm}

    def _on_hand_drag(self, event: Any) -> None:
        with self._pages_lock:
            page = self.pages.get(getattr(event, "client_id", -1))
        if page is None:
            return
        w, x, y, z = self.scene.hand_ctl.wxyz
        angle = math.degrees(2 * math.atan2(z, w))
        angle = round(max(-20.0, min(20.0, angle)) * 2) / 2
        if angle != page.hand.value:
            page.hand.value = angle  # keep the slider in step with the handle
            self.hand(page, angle)

    def apply_delay(self, page: Page) -> None:
        link = delay_changes(page)  # only what the user changed: the rest stays as the stations run it
        if not link:
            page.delay_reply.content = "nothing changed (the inputs show what the stations run)"
            return

        def job() -> None:
            notes: list[str] = []
            replies = set_delay(self.session, self.rig, link, notes=notes)  # the CLI's policy (direct -> mmt)
            self._show(page, replies, "delay", page.delay_reply)
            if notes:
                page.delay_reply.content += " · " + " · ".join(esc(n) for n in notes)
            shown = next((r.data for r in replies.values() if r.ok), None)
            if shown is None:  # rejected: put the station's values back in the inputs
                d = ask(self.session, self.rig, "master", "delay.show")
                shown = d.data if d.ok else None
            if shown:
                show_delay(page, shown)

        self._enqueue(page, job)

    def apply_coupling(self, page: Page) -> None:
        kind = str(page.coupling_dd.value)
        params = {"wave.b_nms_rad": float(page.wave_b.value)} if kind == "wave" else {}

        def job() -> None:
            notes: list[str] = []
            replies = switch_coupling(self.session, self.rig, kind, params, notes)
            self._show(page, replies, f"coupling {kind}", page.coupling_reply)
            if notes:
                page.coupling_reply.content += " · " + " · ".join(esc(n) for n in notes)

        self._enqueue(page, job)

    def select(self, page: Page, side: str) -> None:
        c = page.sides[side]
        args = {"controller": c.law.value, "observer": c.obs.value}
        self._enqueue(
            page,
            lambda: self._show(page, {side: ask(self.session, self.rig, side, "select", args)}, "laws", c.reply),
        )

    def apply_gains(self, page: Page, side: str) -> None:
        c = page.sides[side]
        values = {name: float(h.value) for name, h in c.fields.items() if float(h.value) != c.specs[name].value}

        def job() -> None:
            if not values:
                c.reply.content = f"**{side}**: no gain changed"
                return
            r = ask(self.session, self.rig, side, "gains.set", {"values": values})
            self._show(page, {side: r}, "gains " + ", ".join(f"{k}={v:g}" for k, v in values.items()), c.reply)
            self._load_gains(side)  # show what the station has now (the old values if rejected)

        self._enqueue(page, job)

    def _load_gains(self, side: str) -> bool:
        """Fetch a station's gain schema and values; every page shows them (and builds its inputs)."""
        r = ask(self.session, self.rig, side, "gains.show", timeout_s=1.0)
        if not r.ok:
            return False
        try:  # a station's reply is validated like any message: a bad one is counted, never fatal
            fields, law, obs = r.data.get("fields"), r.data.get("controller"), r.data.get("observer")
            if not isinstance(fields, list) or law not in CONTROLLERS or obs not in OBSERVERS:
                raise ValueError("fields, controller or observer missing or unknown")
            specs = [FieldSpec.from_wire(f) for f in fields[:64]]
        except ValueError as err:
            self.bad_replies += 1
            for page in self._all_pages():
                page.reply_md.content = f"**{side}**: unreadable gains.show reply ({esc(err)}); retrying"
            return False
        self.gain_specs[side], self.laws[side] = specs, (law, obs)
        for page in self._all_pages():
            page.build_gains(side, specs)
            page.sides[side].law.value, page.sides[side].obs.value = law, obs
        return True

    def _request_worker(self) -> None:
        while True:
            job = self.requests.get()
            if job is None:
                return
            try:
                job()
            except Exception as err:  # one bad request must not end the worker
                for page in self._all_pages():
                    page.reply_md.content = f"request failed: {esc(err)}"

    # ----- refresh -----
    def _series(self, now: float, window_s: float) -> dict[str, tuple[np.ndarray, ...]] | None:
        """Every plot's (x, *ys) over the last ``window_s``, and the newest values for the scene."""
        t0 = now - window_s
        with self._lock:
            tm, m = self.buffers["master"].window(t0)
            ts, s = self.buffers["slave"].window(t0)
        if tm.size < 2:
            return None
        x_m = (tm - now).astype(np.float32)
        k = decimate(tm.size)
        nan = np.full(tm.shape, np.nan)

        def on_m(name: str) -> np.ndarray:  # the slave's channel on the master's grid
            return np.interp(tm, ts, s[name]) if ts.size >= 2 else nan

        th_d, th_m, th_s = m["theta_d_rad"], m["theta_rad"], on_m("theta_rad")
        xk = x_m[::k]
        return {
            "angles": (
                xk,
                th_d[::k] * RAD2DEG,
                m["intent_rad"][::k] * RAD2DEG,
                th_m[::k] * RAD2DEG,
                th_s[::k] * RAD2DEG,
            ),
            "errors": (xk, (th_m - th_s)[::k] * RAD2DEG, (th_d - th_s)[::k] * RAD2DEG),
            "torques": (
                xk,
                m["tau_ext_nm"][::k],
                -on_m("tau_ext_nm")[::k],
                m["tau_hat_nm"][::k],
                -on_m("tau_hat_nm")[::k],
            ),
            "pressures": (
                xk,
                m["delta_p_bar"][::k],
                on_m("delta_p_bar")[::k],
                m["p1_bar"][::k],
                m["p2_bar"][::k],
                on_m("p1_bar")[::k],
                on_m("p2_bar")[::k],
            ),
            "rtt": (xk, m["rtt_s"][::k] * 1e3),
            "energy": (xk, m["w_j"][::k] * 1e3, on_m("w_j")[::k] * 1e3, m["pc_j"][::k] * 1e3, on_m("pc_j")[::k] * 1e3),
            "_metrics": (tm, th_d, th_m, th_s),
            "_scene": (
                th_m[-1:],
                s["theta_rad"][-1:] if ts.size else np.zeros(1),
                m["tau_hat_nm"][-1:],
                s["tau_hat_nm"][-1:] if ts.size else np.zeros(1),
                m["tau_ext_nm"][-1:],
                s["tau_ext_nm"][-1:] if ts.size else np.zeros(1),
            ),
        }

    def _refresh(self) -> None:
        now = time.monotonic()
        with self._lock:
            st_m = dict(self.buffers["master"].status)
            st_s = dict(self.buffers["slave"].status)
            fresh = {side: now - self.buffers[side].last_arrival < 1.0 for side in SIDES}
        lines = []
        for side in SIDES:
            up = side in self.alive and fresh[side]
            lines.append(f"{side} **{'online' if up else 'OFFLINE'}**")
        # each direction as its receiver reports it (the other station's view, when it is silent)
        for name, rx, tx in (("m2s", st_s, st_m), ("s2m", st_m, st_s)):
            state = rx.get("link") if rx else tx.get("link_out")
            lines.append(f"{name} {esc(state) if isinstance(state, str) else '–'}")
        differ = disagreements({**st_m, "online": "master" in self.alive}, {**st_s, "online": "slave" in self.alive})
        online_text = (
            "**stations:** "
            + " · ".join(lines)
            + arming_text(st_m, st_s)
            + "".join(f"\n\n⚠ **the stations disagree** on the {esc(d)}" for d in differ)
        )
        d = st_m.get("delay_s")
        conf: dict[str, Any] = d if isinstance(d, dict) else {}
        configured = (num(conf.get("m2s_s")) + num(conf.get("s2m_s"))) * 1e3
        pages = self._all_pages()
        by_window: dict[float, Any] = {}
        for page in pages:
            if page.window_s not in by_window:
                by_window[page.window_s] = self._series(now, page.window_s)
        first = next(iter(by_window.values()), None)
        if first is not None:
            self.metrics_update(st_m, *first["_metrics"])
            self.scene.move(*(float(v[0]) for v in first["_scene"]))
        summary = self._summary(st_m)
        loop_text = self._loop_history(now, st_m, st_s)
        scenario_text = self._scenario_text(st_m)
        coupling_text = self._coupling_text(st_m, st_s)
        for page in pages:
            for md, text in (
                (page.online_md, online_text),
                (page.scenario_md, scenario_text),
                (page.coupling_md, coupling_text),
                (page.loop_md, loop_text),
                (page.summary_md, summary),
            ):
                if md.content != text:  # an unchanged text is not sent: each one re-renders the page's markdown
                    md.content = text
            self._follow(page, st_m)
            series = by_window.get(page.window_s)
            if series is not None:
                for name, data in series.items():
                    if name.startswith("_"):
                        continue
                    if name == "rtt":
                        data = (*data, np.full(data[0].shape, configured, dtype=np.float32))
                    self._set(page, name, *data)
            if len(self._hist) >= 2:
                h = np.array([r for r in self._hist if r[0] >= now - page.window_s], dtype=np.float64)
                if h.shape[0] >= 2:
                    self._set(page, "loop", h[:, 0] - now, h[:, 1], h[:, 2])

    def _follow(self, page: Page, st_m: dict[str, Any]) -> None:
        """The page's selectors follow what the stations run (whoever started it)."""
        name = st_m.get("scenario")
        if isinstance(name, str) and name != page.shown_scenario and name in SCENARIOS:
            page.shown_scenario = name
            page.scn_dd.value = name
        d = st_m.get("delay_s")
        if isinstance(d, dict):  # the network the stations run, whoever set it (CLI, another page)
            now = {key: num(d.get(key)) for key, _, _ in DELAY_INPUTS}
            if now != page.shown_delay and all(math.isfinite(v) for v in now.values()):
                show_delay(page, now, keep_edits=True)
        k = st_m.get("coupling")
        if isinstance(k, str) and k != page.shown_coupling and k in page.coupling_dd.options:
            page.shown_coupling = k
            page.coupling_dd.value = k

    def _coupling_text(self, st_m: dict[str, Any], st_s: dict[str, Any]) -> str:
        kinds = {side: st.get("coupling") for side, st in (("master", st_m), ("slave", st_s)) if st}
        if not kinds:
            return "**coupling:** –"
        text = "**coupling:** " + " · ".join(f"{side} {esc(k)}" for side, k in kinds.items())
        if len(set(map(str, kinds.values()))) > 1 or st_m.get("coupling_mismatch") or st_s.get("coupling_mismatch"):
            text += " · ⚠ **the stations run different couplings**"
        for side, st in (("master", st_m), ("slave", st_s)):
            if st.get("refused"):
                text += f"\n\n⚠ {side}: {esc(st['refused'])}"
        return text

    def _scenario_text(self, st: dict[str, Any]) -> str:
        """The running scenario (whoever started it) and its remaining time."""
        name = st.get("scenario")
        if not name:
            return "**scenario:** –"
        left = num(st.get("scenario_remaining_s"))
        wall = f", wall {esc(st['wall'])}" if st.get("wall") and name != "free-space" else ""
        when = f"{max(left, 0.0):.0f} s left, then manual (hold home)" if math.isfinite(left) else "runs until stopped"
        return f"**scenario: {esc(name)}**{wall} · {when}"

    def _set(self, page: Page, name: str, x: np.ndarray, *ys: np.ndarray) -> None:
        page.plots[name].data = (np.asarray(x, dtype=np.float32), *plottable(ys))

    def metrics_update(
        self, st: dict[str, Any], t: np.ndarray, th_d: np.ndarray, th_m: np.ndarray, th_s: np.ndarray
    ) -> None:
        scn = str(st.get("scenario", ""))
        if scn != self.metrics.scenario:
            self.metrics.reset(scn)
            self.metrics.t_done = time.monotonic() - (
                num(st.get("scenario_time_s")) if math.isfinite(num(st.get("scenario_time_s"))) else 0.0
            )
        self.metrics.update(t, th_d, th_m, th_s)

    def _summary(self, st: dict[str, Any]) -> str:
        t = num(st.get("scenario_time_s"))
        return (
            f"**scenario {esc(self.metrics.scenario or '–')}** ({t if math.isfinite(t) else 0.0:.1f} s, "
            f"{esc(st.get('controller', '?'))}+{esc(st.get('observer', '?'))})\n\n" + self.metrics.table()
        )

    def _loop_history(self, now: float, st_m: dict[str, Any], st_s: dict[str, Any]) -> str:
        self._hist.append((now, num(st_m.get("rate_hz")), num(st_s.get("rate_hz"))))
        g = self.guard

        def field(st: dict[str, Any], key: str) -> str:
            v = num(st.get(key))
            return f"{v:.0f}" if math.isfinite(v) else "–"

        rtt = num(st_m.get("rtt_s")) * 1e3
        ages = [num(st.get("sample_age_s")) * 1e3 for st in (st_s, st_m)]  # m2s (at the slave), s2m
        offset = num(st_m.get("clock_offset_s")) * 1e3
        return (
            f"deadline misses: master {field(st_m, 'deadline_misses')}, slave {field(st_s, 'deadline_misses')} · "
            f"RTT {rtt:.1f} ms · sample age m2s {ages[0]:.1f} ms, s2m {ages[1]:.1f} ms · "
            f"clocks: slave − master {offset:+.1f} ms · sample drops: master {count(st_m.get('sample_drops'))}, slave "
            f"{count(st_s.get('sample_drops'))} · link trips: master {field(st_m, 'link_trips')}, slave "
            f"{field(st_s, 'link_trips')}"
            + (f" · bad telemetry batches: {self.bad_telemetry}" if self.bad_telemetry else "")
            + (f" · bad replies: {self.bad_replies}" if self.bad_replies else "")
            + (f" · refused pages of other origins: {sum(g.refused_origins.values())}" if g.refused_origins else "")
            + (
                f" · client messages dropped: {sum(g.dropped.values())} ("
                + ", ".join(f"{esc(k)} {v}" for k, v in g.dropped.most_common(4))
                + ")"
                if g.dropped
                else ""
            )
        )

    # ----- run -----
    def run(self) -> None:
        sub = self.session.declare_subscriber(keys.telemetry(self.rig), self._on_telemetry)
        presence = Presence(self.session, self.rig)  # pushed, not polled: no reply timeout under load
        worker = threading.Thread(target=self._request_worker, name="requests", daemon=True)
        worker.start()
        loaded = {s: False for s in SIDES}
        last_poll = 0.0
        try:
            period = 1.0 / self.refresh_hz
            next_t = time.monotonic()
            while not self.stop_event.is_set():
                now = time.monotonic()
                self.alive = presence.sides()
                if now - last_poll > 1.0:
                    last_poll = now
                    for side in SIDES:
                        if not loaded[side] and side in self.alive:
                            loaded[side] = self._load_gains(side)
                try:
                    self._refresh()
                except Exception as err:  # a refresh glitch must not end the dashboard
                    for page in self._all_pages():
                        page.reply_md.content = f"refresh failed: {esc(err)}"
                next_t += period
                self.stop_event.wait(max(0.0, next_t - time.monotonic()))
        finally:
            sub.undeclare()
            presence.close()
            try:
                self.requests.put_nowait(None)
            except queue.Full:
                pass
            self.server.stop()
