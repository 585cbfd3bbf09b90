"""A station process: the simulated rig, the station logic and a real-time loop, on Zenoh.

Threads and who owns what:

* the **loop** (main thread) owns every piece of control state. Each tick it advances the rig to
  now, swaps in a pending control change (if any), drains newly arrived samples into the delay
  line, steps the station logic, publishes its sample, and appends a telemetry row;
* the **Zenoh receive callback** only decodes and validates a peer sample and appends it, with its
  arrival time, to a bounded inbox; malformed ones are dropped and counted;
* the **control thread** answers queries: it validates a request against a read-only snapshot,
  hands a complete change to the single-slot mailbox, waits for the loop to apply it at a tick
  boundary, and replies with what was applied (or the reason nothing was);
* the **telemetry thread** encodes and publishes the batched rows, so the loop never waits on it.
"""

from __future__ import annotations

import collections
import dataclasses
import gc
import math
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from bilateral.config import LinkParams, SimConfig
from bilateral.environment import WALL_PRESETS, wall_preset
from bilateral.link import DelayLine, Received
from bilateral.observers import observer_warning
from bilateral.params import ConfigError, Params, with_values
from bilateral.plant import Plant
from bilateral.scenarios import SCENARIOS, make_scenario
from bilateral.record import Record
from bilateral.simulator import PlantFactory, simulated_plant
from bilateral.station import ImpedanceParams, MasterStation, Sample, SideParams, SlaveStation
from protocol import keys
from protocol.gains import GAINS, MASTER_ONLY, FieldSpec
from protocol.messages import ControlSample, DecodeError, Reply, Request, Telemetry
from services.loop import LoopTimer, MonotonicClock
from services.zenoh_setup import open_session

RAD2DEG = 180.0 / math.pi
TELEMETRY_HZ = 50.0

def to_wire(s: Sample) -> bytes:
    return ControlSample(s.seq, s.t_s, s.theta_rad, s.omega_rad_s, s.tau_hat_nm, s.echo_seq, s.echo_hold_s).encode()


def from_wire(c: ControlSample) -> Sample:
    return Sample(c.seq, c.t_s, c.theta_rad, c.omega_rad_s, c.tau_hat_nm, c.echo_seq, c.echo_hold_s)


class ZenohLink:
    """Inbound samples: Zenoh callback -> bounded inbox -> (loop) decode -> delay line -> newest.

    The callback only stamps the arrival time and appends the raw bytes (about a microsecond
    under the interpreter lock); decoding and validation run in the loop, at most ``PER_TICK``
    payloads a tick, so a flood costs the loop a bounded amount of time. The inbox keeps the
    newest ``INBOX`` payloads; anything pushed out is counted as ``overflow``, so every message
    that ever arrived is either used or counted under a drop reason.
    """

    INBOX = 1024
    PER_TICK = 64

    def __init__(self, clock: MonotonicClock, link: LinkParams, direction: str, seed: int = 0) -> None:
        self.direction = direction  # the inbound direction this link emulates ("m2s" at the slave)
        self.line: DelayLine[Sample] = DelayLine(clock, seed=seed)
        self.configure(link)
        self._inbox: collections.deque[tuple[bytes, float]] = collections.deque(maxlen=self.INBOX)
        self.received = 0
        self.drops: collections.Counter[str] = collections.Counter()
        self._overflow = 0  # written by the callback thread only

    def configure(self, link: LinkParams) -> None:
        """Apply this direction's delay, the jitter and the loss."""
        delay = link.m2s_delay_s if self.direction == "m2s" else link.s2m_delay_s
        self.line.configure(delay, link.jitter_s, link.loss)

    def on_sample(self, zsample: Any) -> None:
        """Zenoh callback: stamp and hand over the raw payload. Never raises."""
        try:
            if len(self._inbox) >= self.INBOX:
                self._overflow += 1
            self._inbox.append((zsample.payload.to_bytes(), time.monotonic()))
        except Exception:
            self._overflow += 1

    def accept(self, payload: bytes, arrived_s: float) -> None:
        """Decode and validate one payload; a good one enters the delay line. Never raises."""
        try:
            c = ControlSample.decode(payload)
        except DecodeError as err:
            self.drops[err.reason] += 1
            return
        except Exception:  # the loop must not die of its input
            self.drops["undecodable"] += 1
            return
        self.received += 1
        self.line.send(from_wire(c), arrived_s)

    def poll(self) -> Received[Sample] | None:
        """(Loop) take in up to ``PER_TICK`` arrivals; the newest released sample."""
        inbox = self._inbox
        for _ in range(min(len(inbox), self.PER_TICK)):
            payload, arrived = inbox.popleft()
            self.accept(payload, arrived)
        if self._overflow:
            self.drops["overflow"] = self._overflow
        return self.line.latest()


@dataclasses.dataclass
class Change:
    """A validated change waiting in the mailbox; the loop applies it and fills ``result``."""

    apply: Callable[[], dict[str, Any]]
    done: threading.Event = dataclasses.field(default_factory=threading.Event)
    result: dict[str, Any] | None = None
    error: str = ""


def gain_specs(side: str, params: SideParams, impedance: ImpedanceParams) -> list[FieldSpec]:
    """The run-time gains of a side with their current values and the library's bounds."""
    out = []
    for name, (group, path) in GAINS.items():
        if side == "slave" and name in MASTER_ONLY:
            continue
        parts = path.split(".")
        holder: Params = impedance if parts[0] == "impedance" else params
        for p in parts[1:-1] if parts[0] == "impedance" else parts[:-1]:
            holder = getattr(holder, p)
        f = next(f for f in dataclasses.fields(holder) if f.name == parts[-1])
        m = f.metadata
        out.append(FieldSpec(name, group, float(getattr(holder, parts[-1])), float(f.default), m["lo"], m["hi"],
                             m["lo_open"], m["hi_open"], m["unit"], m["doc"]))
    return out


def nested(path: str, value: Any) -> dict[str, Any]:
    """``"a.b.c", v`` -> ``{"a": {"b": {"c": v}}}``."""
    out: dict[str, Any] = {}
    cur = out
    parts = path.split(".")
    for p in parts[:-1]:
        cur = cur.setdefault(p, {})
    cur[parts[-1]] = value
    return out


def merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    for k, v in b.items():
        if isinstance(v, dict) and isinstance(a.get(k), dict):
            merge(a[k], v)
        else:
            a[k] = v
    return a


class StationRuntime:
    """One station (master or slave) running in real time over Zenoh."""

    def __init__(self, side: str, config: SimConfig, rig: str, rate_hz: float, zconf: zenoh.Config,
                 scenario: str = "manual", rt_priority: int = 0, plant_factory: PlantFactory = simulated_plant) -> None:
        if side not in keys.SIDES:
            raise ValueError(side)
        self.rt_priority = rt_priority
        self.scheduling = "normal"
        self.side = side
        self.rig = rig
        self.config = config
        self.period_s = 1.0 / rate_hz
        self.zconf = zconf
        self.clock = MonotonicClock()
        self.link_params = config.link
        self.link = ZenohLink(self.clock, config.link, "s2m" if side == "master" else "m2s", config.seed)
        self.plant: Plant = plant_factory(side, config, self.clock, self.period_s)
        q = config.encoder_quantum(side)
        if side == "master":
            self.station: MasterStation | SlaveStation = MasterStation(
                config.master, config.nominal, config.impedance, config.watchdog, q)
        else:
            self.station = SlaveStation(config.slave, config.nominal, config.reference_filter, config.watchdog, q)
        self.mailbox: Change | None = None
        self._mail_lock = threading.Lock()
        self.stop_event = threading.Event()
        self.request_drops: collections.Counter[str] = collections.Counter()
        self.requests_ok = 0
        self.status: dict[str, Any] = {}
        self.timing: dict[str, float] = {"rate_hz": 0.0}
        self.scenario_name = ""
        self.scenario_t0 = 0.0
        self.scenario_duration = math.inf
        self.wall_name = ""
        self._telemetry_q: queue.SimpleQueue[dict[str, list[float]] | None] = queue.SimpleQueue()
        self._queries: queue.Queue[Any] = queue.Queue(maxsize=64)  # None stops the control thread
        self._initial_scenario = scenario
        self.timer: LoopTimer | None = None

    # ----- scenario handling (loop thread) -----
    def _start_scenario(self, name: str, wall: str | None, now: float) -> dict[str, Any]:
        scn = make_scenario(name, self.config.scenarios, wall_preset(wall) if wall else None)
        if isinstance(self.station, MasterStation):
            self.station.set_task(scn.reference, scn.impedance, now)
        if self.plant.world is not None:  # a simulated arm: its wall or operator's hand changes too
            self.plant.world.start(scn, self.side)
        self.scenario_name = name
        self.wall_name = wall or ("" if scn.wall is None else next(
            (k for k, v in WALL_PRESETS.items() if v == scn.wall), "custom"))
        self.scenario_t0 = now
        self.scenario_duration = scn.duration_s
        return {"scenario": name, "wall": self.wall_name, "duration_s": scn.duration_s}

    # ----- control requests (control thread) -----
    def _on_query(self, query: Any) -> None:
        try:
            self._queries.put_nowait(query)
        except queue.Full:
            self.request_drops["busy"] += 1
            try:
                query.reply_err(Reply(False, error="busy: too many requests in flight").encode())
            except Exception:
                pass

    def _post(self, apply: Callable[[], dict[str, Any]], timeout: float = 2.0) -> Reply:
        change = Change(apply)
        with self._mail_lock:  # one change in flight at a time
            self.mailbox = change
            if not change.done.wait(timeout):
                self.mailbox = None
                return Reply(False, error="the control loop did not take the change in time; nothing applied")
        if change.error:
            return Reply(False, error=change.error)
        return Reply(True, data=change.result or {})

    def handle(self, req: Request) -> Reply:
        """Validate a request against the current state; post changes to the loop."""
        st = self.station
        a = req.args
        if req.op == "status":
            return Reply(True, data=self.snapshot())
        if req.op == "gains.show":
            imp = st.impedance_params if isinstance(st, MasterStation) else ImpedanceParams()
            return Reply(True, data={"side": self.side, "controller": st.side.controller, "observer": st.side.observer,
                                     "fields": [f.to_wire() for f in gain_specs(self.side, st.side, imp)]})
        if req.op == "gains.set":
            values = a.get("values")
            if not isinstance(values, dict) or not values:
                return Reply(False, error="gains.set needs values: {name: number}")
            side_changes: dict[str, Any] = {}
            imp_changes: dict[str, Any] = {}
            for name, v in values.items():
                if name not in GAINS:
                    return Reply(False, error=f"{name}: not a run-time gain (known: {', '.join(GAINS)})")
                if name in MASTER_ONLY and self.side != "master":
                    return Reply(False, error=f"{name}: only the master has an impedance filter")
                path = GAINS[name][1]
                if path.startswith("impedance."):
                    merge(imp_changes, nested(path.removeprefix("impedance."), v))
                else:
                    merge(side_changes, nested(path, v))
            try:
                new_side = with_values(st.side, side_changes, self.side)
                new_imp = with_values(st.impedance_params, imp_changes, "impedance") if imp_changes else None  # type: ignore[union-attr]
            except ConfigError as err:
                return Reply(False, error=f"{err.key.split('.')[-1].rstrip('_')}: {err.reason}; nothing changed")

            def apply() -> dict[str, Any]:
                st.apply_side(new_side)
                if new_imp is not None and isinstance(st, MasterStation):
                    st.set_impedance(new_imp, self.period_s)
                return {"applied": values}
            return self._post(apply)
        if req.op == "select":
            changes = {k: a[k] for k in ("controller", "observer") if k in a}
            if not changes or set(a) - {"controller", "observer"}:
                return Reply(False, error="select takes controller and/or observer")
            try:
                new_side = st.side.replace(**changes)
            except ConfigError as err:
                return Reply(False, error=f"{err}; nothing changed")

            def apply() -> dict[str, Any]:
                st.apply_side(new_side)
                out = {"controller": new_side.controller, "observer": new_side.observer}
                warning = observer_warning(new_side.controller, new_side.observer)
                if warning:
                    out["warning"] = warning
                return out
            return self._post(apply)
        if req.op == "delay.show":
            return Reply(True, data=delay_dict(self.link_params))
        if req.op == "delay.set":
            unknown = set(a) - {"m2s_ms", "s2m_ms", "jitter_ms", "loss"}
            if unknown:
                return Reply(False, error=f"{sorted(unknown)[0]}: unknown delay setting (m2s_ms, s2m_ms, jitter_ms, loss)")
            changes = {}
            for key, field, scale in (("m2s_ms", "m2s_delay_s", 1e-3), ("s2m_ms", "s2m_delay_s", 1e-3),
                                      ("jitter_ms", "jitter_s", 1e-3), ("loss", "loss", 1.0)):
                if key in a:
                    v = a[key]
                    if isinstance(v, bool) or not isinstance(v, (int, float)):
                        return Reply(False, error=f"{key}: {v!r} is not a number; nothing changed")
                    changes[field] = v * scale
            try:
                new_link = self.link_params.replace(**changes)
            except ConfigError as err:  # said back in the units the request used: ms, and % for loss
                key = {"m2s_delay_s": "m2s_ms", "s2m_delay_s": "s2m_ms", "jitter_s": "jitter_ms", "loss": "loss"}[err.key]
                meta = LinkParams.schema()[err.key]
                if key == "loss":
                    text = f"{a[key] * 100:g}% is out of range (allowed 0% to 100%)"
                else:
                    text = f"{a[key]:g} ms is out of range (allowed {meta['lo'] * 1e3:g} to {meta['hi'] * 1e3:g} ms)"
                return Reply(False, error=f"{key.removesuffix('_ms')}: {text}; nothing changed")

            def apply() -> dict[str, Any]:
                self.link_params = new_link
                self.link.configure(new_link)
                return delay_dict(new_link)
            return self._post(apply)
        if req.op == "scenario.start":
            name = a.get("name")
            wall = a.get("wall")
            if name not in SCENARIOS:
                return Reply(False, error=f"name: {name!r} is not one of: {', '.join(SCENARIOS)}")
            if wall is not None and wall not in WALL_PRESETS:
                return Reply(False, error=f"wall: {wall!r} is not one of: {', '.join(WALL_PRESETS)}")
            return self._post(lambda: self._start_scenario(name, wall, self.clock.now()))
        if req.op in ("scenario.stop", "safe"):
            return self._post(lambda: self._start_scenario("manual", self.wall_name or None, self.clock.now()))
        if req.op == "hand":
            if self.side != "master":
                return Reply(False, error="hand: only the master has an operator")
            v = a.get("angle_deg")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not -45.0 <= v <= 45.0:
                return Reply(False, error=f"angle_deg: {v!r} must be a number in [-45, 45]; nothing changed")

            def apply() -> dict[str, Any]:
                world = self.plant.world
                if world is None:
                    raise ConfigError("hand", "on a real rig the operator's hand is their own")
                try:
                    world.move_hand(v * math.pi / 180.0)
                except ValueError as err:
                    raise ConfigError("hand", str(err)) from None
                return {"angle_deg": v}
            return self._post(apply)
        return Reply(False, error=f"{req.op}: not handled")

    def _control_thread(self) -> None:
        while True:
            query = self._queries.get()  # blocks without holding the interpreter lock
            if query is None:
                return
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                try:
                    req = Request.decode(payload)
                except DecodeError as err:
                    self.request_drops[err.reason] += 1
                    reply = Reply(False, error=f"rejected request ({err}); nothing changed")
                else:
                    reply = self.handle(req)
                    if reply.ok:
                        self.requests_ok += 1
                    else:
                        self.request_drops["rejected"] += 1
                query.reply(keys.control(self.rig, self.side), reply.encode())
            except Exception as err:  # never let one request kill the control thread
                self.request_drops["error"] += 1
                print(f"teleop {self.side}: request failed: {err!r}", file=sys.stderr)
            finally:
                del query

    def snapshot(self) -> dict[str, Any]:
        """The status the loop last wrote, with the timing figures this thread computes."""
        out = dict(self.status)
        out.update(self.timing)
        if self.timer is not None:
            out["ticks"] = self.timer.stats.ticks
            out["deadline_misses"] = self.timer.stats.misses
        return out

    def _telemetry_thread(self, publisher: Any) -> None:
        """Publish telemetry batches; keep the loop-timing percentiles (off the loop thread)."""
        seq = 0
        window = max(100, int(2.0 / self.period_s))  # last 2 s of ticks
        late: collections.deque[float] = collections.deque(maxlen=window)
        comp: collections.deque[float] = collections.deque(maxlen=window)
        starts: collections.deque[float] = collections.deque(maxlen=window)
        last_summary = 0.0
        while True:
            rows = self._telemetry_q.get()
            if rows is None:
                return
            late.extend(rows["late_s"])
            comp.extend(rows["compute_s"])
            starts.extend(rows["t_s"])
            now = time.monotonic()
            if now - last_summary >= 0.5:
                last_summary = now
                lat, cmp_ = np.asarray(late) * 1e3, np.asarray(comp) * 1e3
                span = starts[-1] - starts[0] if len(starts) > 1 else 0.0
                self.timing = {
                    "rate_hz": (len(starts) - 1) / span if span > 0 else 0.0,
                    "period_error_p50_ms": float(np.percentile(lat, 50)),
                    "period_error_p99_ms": float(np.percentile(lat, 99)),
                    "period_error_max_ms": float(lat.max()),
                    "compute_p50_ms": float(np.percentile(cmp_, 50)),
                    "compute_max_ms": float(cmp_.max()),
                }
            msg = Telemetry(self.side, seq, {k: np.asarray(v, dtype=np.float32) for k, v in rows.items()},
                            self.snapshot())
            try:
                publisher.put(msg.encode())
            except Exception as err:
                print(f"teleop {self.side}: telemetry publish failed: {err!r}", file=sys.stderr)
            seq += 1

    # ----- the loop -----
    def _status(self, now: float) -> dict[str, Any]:
        st = self.station
        own_err = st.ref[0] - st.theta_rad
        rx = self.link.line.latest()
        peer = rx.sample if rx is not None else None
        pair_err = ((st.theta_rad - peer.theta_rad) if self.side == "master" else (peer.theta_rad - st.theta_rad)) \
            if peer is not None else math.nan
        return {
            "side": self.side, "rig": self.rig, "online": True, "uptime_s": now - self.t_start,
            "t_start_mono": self.t_start,  # telemetry t_s is relative to this (same-host alignment)
            "rate_target_hz": 1.0 / self.period_s,
            "rtt_ms": st.rtt_s * 1e3, "link": st.link if st.link != "waiting" else "lost", "link_state": st.link,
            "link_trips": st.link_trips, "delay_ms": delay_dict(self.link_params),
            "tracking_error_deg": own_err * RAD2DEG, "pair_error_deg": pair_err * RAD2DEG,
            "theta_deg": st.theta_rad * RAD2DEG, "tau_hat_nm": st.tau_hat_nm,
            "estimates_nm": dict(st.bank.estimates), "delta_p_bar": st.delta_p_bar,
            "controller": st.side.controller, "observer": st.side.observer,
            "scenario": self.scenario_name, "wall": self.wall_name,
            "scenario_time_s": now - self.scenario_t0,
            "scenario_remaining_s": (self.scenario_duration - (now - self.scenario_t0))
            if math.isfinite(self.scenario_duration) else None,
            "samples_received": self.link.received, "sample_drops": dict(self.link.drops),
            "samples_lost_emulated": self.link.line.lost,
            "requests_ok": self.requests_ok, "request_drops": dict(self.request_drops),
            "fade": getattr(st, "fade", None), "scheduling": self.scheduling,
        }

    def run(self) -> int:
        """Open the session, run until SIGINT/SIGTERM or :attr:`stop_event`, close everything."""
        sys.setswitchinterval(2e-4)  # keep GIL hand-offs to the network threads short
        session = open_session(self.zconf)
        try:
            return self._run(session)
        finally:
            session.close()

    def _run(self, session: Any) -> int:
        rig, side = self.rig, self.side
        pub = session.declare_publisher(keys.outbound(rig, side), express=True, priority=zenoh.Priority.REAL_TIME,
                                        congestion_control=zenoh.CongestionControl.DROP)
        tpub = session.declare_publisher(keys.telemetry(rig, side), congestion_control=zenoh.CongestionControl.DROP)
        sub = session.declare_subscriber(keys.inbound(rig, side), self.link.on_sample)
        qbl = session.declare_queryable(keys.control(rig, side), self._on_query)
        token = session.liveliness().declare_token(keys.alive(rig, side))
        threads = [threading.Thread(target=self._control_thread, name="control", daemon=True),
                   threading.Thread(target=self._telemetry_thread, args=(tpub,), name="telemetry", daemon=True)]
        for th in threads:
            th.start()
        try:
            self._loop(pub)
        finally:
            self.stop_event.set()
            self._telemetry_q.put(None)
            try:
                self._queries.put(None, timeout=1.0)
            except queue.Full:
                pass
            for th in threads:
                th.join(timeout=2.0)
            for entity in (token, qbl, sub, tpub, pub):
                try:
                    entity.undeclare()
                except Exception:
                    pass
        return 0

    def _loop(self, pub: Any) -> None:
        # The cyclic collector would pause the loop for milliseconds at random; the loop makes no
        # reference cycles, so it is frozen and disabled here, and generation 0 is swept once a
        # second at a known point instead.
        gc.collect()
        gc.freeze()
        gc.disable()
        self._realtime()
        try:
            self._ticks(pub)
        finally:
            self.plant.close()  # valves balanced, device released, whatever ended the loop
            gc.enable()

    def _realtime(self) -> None:
        """Put the loop thread (only it) under SCHED_FIFO if asked and permitted."""
        if self.rt_priority <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
            self.scheduling = f"fifo:{self.rt_priority}"
        except (AttributeError, PermissionError, OSError) as err:
            print(f"teleop {self.side}: real-time priority {self.rt_priority} not available ({err}); "
                  "running with normal scheduling", file=sys.stderr, flush=True)

    def _ticks(self, pub: Any) -> None:
        dt = self.period_s
        clock = self.clock
        self.timer = timer = LoopTimer(clock, dt)
        self.t_start = clock.now()
        self.plant.connect()
        self._start_scenario(self._initial_scenario, None, self.t_start)
        st = self.station
        st.prepare(dt)
        plant = self.plant
        record = Record()
        late: list[float] = []  # loop timing, telemetry only
        compute: list[float] = []
        batch = max(1, int(round(1.0 / (TELEMETRY_HZ * dt))))
        status_every = max(1, int(round(0.1 / dt)))  # live fields at 10 Hz
        gc_every = max(1, int(round(1.0 / dt)))
        dp = 0.0
        n = 0
        while not self.stop_event.is_set():
            now = timer.wait()
            meas = plant.read()
            truth = plant.truth()
            change = self.mailbox
            if change is not None:
                self.mailbox = None
                try:
                    change.result = change.apply()
                except ConfigError as err:
                    change.error = f"{err}; nothing changed"
                except Exception as err:  # a change must never kill the loop
                    change.error = f"{type(err).__name__}: {err}; nothing changed"
                change.done.set()
            if now - self.scenario_t0 > self.scenario_duration:
                self._start_scenario("manual", self.wall_name or None, now)
            rx = self.link.poll()
            dp, sample = st.step(meas.theta_rad, meas.p1_bar, meas.p2_bar, rx, now, dt)
            plant.command(dp)
            try:
                pub.put(to_wire(sample))
            except Exception:
                pass  # the loop keeps its rate; the peer's watchdog will notice
            record.add(now - self.t_start, st, meas, truth, rx)
            if plant.world is not None:
                record.set_last("intent_rad", plant.world.intent_rad())
            late.append(now - timer.deadline)
            compute.append(timer.last_compute_s)  # the previous tick's
            n += 1
            if n % gc_every == 0:
                gc.collect(0)
            if n % status_every == 0 or not self.status:
                self.status = self._status(now)
            if n % batch == 0:
                rows = record.take()
                rows["late_s"], rows["compute_s"] = late, compute
                self._telemetry_q.put(rows)
                late, compute = [], []
            timer.done()


def delay_dict(link: LinkParams) -> dict[str, float]:
    """Configured emulation in milliseconds (as the CLI and dashboard show it)."""
    return {"m2s": link.m2s_delay_s * 1e3, "s2m": link.s2m_delay_s * 1e3, "jitter": link.jitter_s * 1e3,
            "loss": link.loss}


def load_plant_factory(spec: str) -> PlantFactory:
    """``module:Factory`` -> the callable, or a :class:`ConfigError` saying what is wrong."""
    import importlib

    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ConfigError("plant", f"{spec!r} is not module:Factory (e.g. examples.daq_plant:make_plant)")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ConfigError("plant", f"cannot import {module_name!r}: {err}") from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise ConfigError("plant", f"{module_name!r} has no callable {attr!r}")
    return factory  # type: ignore[no-any-return]


def run_station(side: str, config: SimConfig, rig: str, rate_hz: float, zconf: zenoh.Config,
                scenario: str = "manual", rt_priority: int = 0,
                plant_factory: PlantFactory = simulated_plant) -> int:
    """Entry point of ``teleop master`` / ``teleop slave``: run until SIGINT or SIGTERM."""
    rt = StationRuntime(side, config, rig, rate_hz, zconf, scenario, rt_priority, plant_factory)

    def stop(signum: int, frame: Any) -> None:
        rt.stop_event.set()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print(f"teleop {side}: rig {rig!r}, {rate_hz:g} Hz, scenario {scenario}", file=sys.stderr, flush=True)
    chosen = config.master if side == "master" else config.slave
    warning = observer_warning(chosen.controller, chosen.observer)
    if warning:
        print(f"teleop {side}: {warning}", file=sys.stderr, flush=True)
    return rt.run()
