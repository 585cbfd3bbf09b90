"""A station process: a plant (the simulated rig by default, or a driver), the station logic and a
real-time loop, on Zenoh.

Threads and who owns what:

* the **loop** (main thread) owns every piece of control state. Each tick it reads the plant (a
  simulated rig first advances to now), swaps in a pending control change (if any), drains newly
  arrived samples into the delay line, steps the station logic, commands the valves, publishes its
  sample, and appends a telemetry row;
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
import json
import logging
import math
import os
import queue
import secrets
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from bilateral import kernels
from bilateral.config import SimConfig
from bilateral.coupling import COUPLINGS
from bilateral.environment import WALL_PRESETS, wall_preset
from bilateral.journal import perform
from bilateral.observers import observer_warning
from bilateral.params import ConfigError, as_dict
from bilateral.plant import Plant, simulated
from bilateral.record import Record, TickLog
from bilateral.scenarios import make_scenario
from bilateral.simulator import PlantFactory, make_door, make_station, simulated_plant
from bilateral.station import Station
from bilateral.tick import Driver
from protocol import keys
from protocol.client import SAFETY_OPS, ask
from protocol.messages import READ_ONLY_OPS, DecodeError, Event, Reply, Request
from protocol.status import StationStatus
from services.link import ZenohLink
from services.loop import LoopTimer, MonotonicClock
from services.recording import Recorder, header
from services.requests import (
    Arm,
    Change,
    Disarm,
    MoveHand,
    RequestHandler,
    SetCoupling,
    SetLink,
    SetSide,
    StartScenario,
    coupling_dict,
    link_dict,
)
from services.signals import stop_on_signals
from services.telemetry import TELEMETRY_HZ, Batch, publish_telemetry
from services.zenoh_setup import open_session

log = logging.getLogger("teleop.station")
MAX_PENDING = 64  # other requests waiting; beyond this they are refused as busy
RAD2DEG = 180.0 / math.pi


class Letter:
    """One change on its way from the control thread to the loop, and what became of it."""

    def __init__(self, change: Change) -> None:
        self.change = change
        self.done = threading.Event()
        self.result: dict[str, Any] | None = None
        self.error = ""

    def deliver(self, apply: Callable[[Change, float], dict[str, Any]], now: float) -> None:
        """(Loop) apply it at ``now``; a failure is the reply's error, never the loop's."""
        try:
            self.result = apply(self.change, now)
        except ConfigError as err:
            self.error = f"{err}; nothing changed"
        except Exception as err:  # a change must never kill the loop
            self.error = f"{type(err).__name__}: {err}; nothing changed"
        self.done.set()


class Mailbox:
    """A single slot between the control thread and the loop. A change the loop has not taken by
    the timeout is withdrawn (the reply says nothing was applied, and nothing is); one it has taken
    is waited for, and its reply says what was applied."""

    def __init__(self) -> None:
        self._lock = threading.Lock()  # the slot
        self._one = threading.Lock()  # one change in flight at a time
        self._slot: Letter | None = None

    def post(self, change: Change, timeout: float = 2.0) -> Reply:
        """(Control thread) hand ``change`` to the loop; its reply once applied or withdrawn."""
        letter = Letter(change)
        with self._one:
            with self._lock:
                self._slot = letter
            if not letter.done.wait(timeout):
                with self._lock:
                    withdrawn = self._slot is letter
                    if withdrawn:
                        self._slot = None
                if withdrawn:
                    return Reply(False, error="the control loop did not take the change in time; nothing applied")
                letter.done.wait()  # taken: the loop is applying it within this tick
        if letter.error:
            return Reply(False, error=letter.error)
        return Reply(True, data=letter.result or {})

    def take(self) -> Letter | None:
        """(Loop) the waiting change, if any; once taken it cannot be withdrawn."""
        if self._slot is None:  # (the common case, without the lock)
            return None
        with self._lock:
            letter, self._slot = self._slot, None
        return letter


class StationRuntime:
    """One station (master or slave) running in real time over Zenoh."""

    def __init__(
        self,
        side: str,
        config: SimConfig,
        rig: str,
        rate_hz: float,
        zconf: zenoh.Config,
        scenario: str = "manual",
        rt_priority: int = 0,
        plant_factory: PlantFactory = simulated_plant,
        record: str = "",
        overwrite: bool = False,
        spin_s: float | None = None,
    ) -> None:
        if side not in keys.SIDES:
            raise ValueError(side)
        self.rt_priority = rt_priority
        self.scheduling = "normal"
        self.side = side
        self.rig = rig
        self.period_s = 1.0 / rate_hz
        # the running configuration: one, with the loop's own period in it; every applied change
        # (gains, laws, impedance, delay, coupling, scenario) makes the next one
        self.config = dataclasses.replace(config, dt_s=self.period_s)
        self.zconf = zconf
        # the deadline's busy-wait: learnt from this machine's wake-ups (None), or as the user set it
        self.clock = MonotonicClock(spin_s=spin_s)
        self.plant: Plant = plant_factory(side, self.config, self.clock, self.period_s)
        sim = simulated(self.plant)
        self.world = sim.world if sim is not None else None  # a simulated arm's wall or hand
        self.has_world = self.world is not None
        # this run's number in every sample: a restarted station is told from a replay of this one
        self.station: Station = make_station(side, self.config, epoch=secrets.randbits(52) | 1)
        self.link = ZenohLink(
            self.clock,
            self.config.link,
            "s2m" if side == "master" else "m2s",
            make_door(side, self.config, self.station),
            self.config.seed,
        )
        if kernels.default() and kernels.available():  # TELEOP_KERNELS=compiled
            t0 = time.monotonic()
            self.station.compile(self.period_s)
            self.link.door.compile()
            log.info("teleop %s: the tick and the door compiled (%.1f s)", side, time.monotonic() - t0)
        self.mailbox = Mailbox()
        self.stop_event = threading.Event()
        self.request_drops: collections.Counter[str] = collections.Counter()
        self.requests_ok = 0
        self.status: dict[str, Any] = {}
        self.timing: dict[str, float] = {"rate_hz": 0.0}
        self.scenario_name = ""
        self.scenario_t0 = 0.0
        self.scenario_duration = math.inf
        self.wall_name = ""
        self._telemetry_q: queue.SimpleQueue[Batch | None] = queue.SimpleQueue()
        # (priority, arrival, query, decoded request); safety requests first; a None query stops it
        self._queries: queue.PriorityQueue[tuple[int, int, Any, Any]] = queue.PriorityQueue()
        self._queue_lock = threading.Lock()
        self._pending_normal = 0
        self._query_n = 0
        self._initial_scenario = scenario
        self.timer: LoopTimer | None = None
        self.requests = RequestHandler(self)
        self.record_path = record
        self.overwrite = overwrite
        self.recorder: Recorder | None = None
        self.ticklog = TickLog()
        self._events_pub: Any = None
        self._ticked = threading.Event()  # the loop's first tick is done: announce the station

    # ----- what a request handler reads (services.requests.StationView) -----
    def coupling_state(self) -> tuple[dict[str, float], bool]:
        """The coupling's energies and whether the peer's samples say it runs another."""
        return self.station.coupling.energy.as_dict(), self.station.coupling_mismatch

    def header(self) -> dict[str, Any]:
        """The recording header of this station as it runs now."""
        return header([self.side], as_dict(self.config), self.period_s, "station", self.rig)

    # ----- changes (loop thread) -----
    def apply(self, change: Change, now: float) -> dict[str, Any]:
        """(Loop) apply one validated change at this tick boundary: the journaled operations, the
        next running configuration, an event. What it returns is the request's reply data."""
        if isinstance(change, tuple):  # several at one tick boundary (``safe``: disarm, then stop)
            out: dict[str, Any] = {}
            for part in change:
                out.update(self.apply(part, now))
            return out
        if isinstance(change, (Arm, Disarm)):
            if isinstance(change, Arm):
                self.perform("arm", {"now_s": now})
            else:
                self.perform("disarm", {"why": change.why, "now_s": now})
            a = self.station.arming
            return {"arming": a.state, "arming_why": a.why, "arming_changes": a.changes}
        if isinstance(change, SetSide):
            self.perform("apply_side", {"side": as_dict(change.side)})
            config = (
                dataclasses.replace(self.config, master=change.side)
                if self.side == "master"
                else dataclasses.replace(self.config, slave=change.side)
            )
            if change.impedance is not None:
                self.perform("set_impedance", {"params": as_dict(change.impedance), "dt": self.period_s})
                config = dataclasses.replace(config, impedance=change.impedance)
            self.config = config
            self.event(change.event, change.detail, now)
            warning = observer_warning(change.side.controller, change.side.observer)
            return {**change.detail, **({"warning": warning} if warning and change.event == "laws" else {})}
        if isinstance(change, SetLink):
            self.link.configure(change.link)
            self.config = dataclasses.replace(self.config, link=change.link)
            self.event("delay", link_dict(change.link), now)
            return link_dict(change.link)
        if isinstance(change, StartScenario):
            return self.start_scenario(change.name, change.wall, now)
        if isinstance(change, SetCoupling):
            self.perform("set_coupling", {"params": as_dict(change.params), "now_s": now})
            self.config = dataclasses.replace(self.config, coupling=change.params)
            self.event("coupling", {"coupling": change.params.kind, "params": as_dict(change.params)}, now)
            return coupling_dict(change.params, self.station.coupling.energy.as_dict(), False)
        if isinstance(change, MoveHand):
            world = self.world
            if world is None:
                raise ConfigError("hand", "on a real rig the operator's hand is their own")
            try:
                world.move_hand(change.angle_rad)
            except ValueError as err:
                raise ConfigError("hand", str(err)) from None
            return {"angle_deg": math.degrees(change.angle_rad)}
        raise TypeError(f"{change!r} is not a change")

    # ----- scenario handling (loop thread) -----
    def start_scenario(self, name: str, wall: str | None, now: float) -> dict[str, Any]:
        """(Loop) both the station's task and, on a simulated rig, its world."""
        scn = make_scenario(name, self.config.scenarios, wall_preset(wall) if wall else None)
        self.perform(
            "start_task", {"name": name, "wall": as_dict(scn.wall) if scn.wall is not None else None, "now_s": now}
        )
        if self.world is not None:  # a simulated arm: its wall or operator's hand changes too
            self.world.start(scn, self.side)
        self.scenario_name = name
        self.config = dataclasses.replace(self.config, scenario=name)
        self.wall_name = wall or (
            "" if scn.wall is None else next((k for k, v in WALL_PRESETS.items() if v == scn.wall), "custom")
        )
        self.scenario_t0 = now
        self.scenario_duration = scn.duration_s
        out = {"scenario": name, "wall": self.wall_name, "duration_s": scn.duration_s}
        self.event("scenario", out, now)
        return out

    def perform(self, op: str, args: dict[str, Any]) -> None:
        """(Loop) a journaled operation on the station (replay does the same: bilateral/journal.py)."""
        perform(self.station, op, args, self.config.scenarios, self.ticklog.journal if self.recorder else None)

    def event(self, kind: str, detail: dict[str, Any], now: float | None = None) -> None:
        """Publish an event (and record it). Never raises."""
        ev = Event(self.side, kind, self.clock.now() if now is None else now, detail)
        try:
            if self.recorder is not None:
                self.recorder.put("/events", int(ev.t_s * 1e9), ev.as_dict())
            if self._events_pub is not None:
                self._events_pub.put(ev.encode())
        except Exception as err:
            log.debug("event %s not published: %r", kind, err)

    # ----- control requests (control thread) -----
    def _on_query(self, query: Any) -> None:
        """(Zenoh thread) queue a request: safety requests ahead of all others and never refused."""
        # a decoding failure travels as (reason, text), never as the exception: its traceback would
        # keep the query alive, and Zenoh ends a query (its final message) only when it is released
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            req: Request | tuple[str, str] = Request.decode(payload)
        except DecodeError as err:
            req = (err.reason, str(err))
        except Exception:
            req = ("undecodable", "undecodable")
        safety = isinstance(req, Request) and req.op in SAFETY_OPS
        with self._queue_lock:
            self._query_n += 1
            if not safety and self._pending_normal >= MAX_PENDING:
                self.request_drops["busy"] += 1
                busy = True
            else:
                self._pending_normal += 0 if safety else 1
                self._queries.put((0 if safety else 1, self._query_n, query, req))
                busy = False
        if busy:  # the cheapest answer under a flood: none (the asker's query ends with no reply)
            return

    def _control_thread(self) -> None:
        while True:
            prio, _, query, req = self._queries.get()  # blocks without holding the interpreter lock
            if query is None:
                return
            if prio == 1:
                with self._queue_lock:
                    self._pending_normal -= 1
            try:
                key = str(query.key_expr)
                if isinstance(req, tuple):
                    self.request_drops[req[0]] += 1
                    reply = Reply(False, error=f"rejected request ({req[0]}: {req[1]}); nothing changed")
                elif req.op not in READ_ONLY_OPS and key == keys.info(self.rig, self.side):
                    self.request_drops["read_only_key"] += 1
                    reply = Reply(
                        False,
                        error=f"{req.op}: {key} serves read-only requests; a change goes to "
                        f"{keys.control(self.rig, self.side)}; nothing changed",
                    )
                else:
                    answer = self.requests.handle(req)
                    reply = answer if isinstance(answer, Reply) else self.mailbox.post(answer)
                    if reply.ok:
                        self.requests_ok += 1
                    else:
                        self.request_drops["rejected"] += 1
                query.reply(key, reply.encode())
                if not isinstance(req, tuple) and req.op not in READ_ONLY_OPS:  # reading changes nothing
                    self._request_event(query, req, reply)
            except Exception as err:  # never let one request kill the control thread
                self.request_drops["error"] += 1
                log.error("teleop %s: request failed: %r", self.side, err)
            finally:
                del query, req

    def _request_event(self, query: Any, req: Request, reply: Reply) -> None:
        try:
            who = query.attachment.to_bytes().decode(errors="replace") if query.attachment is not None else "unknown"
        except Exception:
            who = "unknown"
        detail = {
            "op": req.op,
            "args": req.args,
            "from": who,
            "ok": reply.ok,
            "error": reply.error,
            "data": {} if req.op.endswith(".show") else reply.data,
        }
        now = self.clock.now()
        if self.recorder is not None:
            self.recorder.put("/requests", int(now * 1e9), {"side": self.side, **detail, "t_s": now})
        if self._events_pub is not None:
            try:
                self._events_pub.put(Event(self.side, "request", now, detail).encode())
            except Exception:
                pass

    def _set_timing(self, timing: dict[str, float]) -> None:
        self.timing = timing

    def snapshot(self) -> dict[str, Any]:
        """The status the loop last wrote, with the timing figures this thread computes."""
        out = dict(self.status)
        out.update(self.timing)
        if self.timer is not None:
            out["ticks"] = self.timer.stats.ticks
            out["deadline_misses"] = self.timer.stats.misses
        return out

    # ----- the loop -----
    def _status(self, now: float) -> dict[str, Any]:
        st = self.station
        rx = self.link.line.latest()
        peer = rx.sample if rx is not None else None
        pair = (
            ((st.theta_rad - peer.theta_rad) if self.side == "master" else (peer.theta_rad - st.theta_rad))
            if peer is not None
            else math.nan
        )
        return StationStatus(
            online=True,
            side=self.side,
            rig=self.rig,
            uptime_s=now - self.t_start,
            t_start_mono=self.t_start,
            rate_target_hz=1.0 / self.period_s,
            scheduling=self.scheduling,
            kernels="compiled" if st.compiled else "python",
            spin_us=self.clock.spin_s * 1e6,
            rtt_s=st.rtt_s,
            clock_offset_s=st.clock_offset_s,
            sample_age_s=(now - (peer.t_s - st.clock_offset_s)) if peer is not None else math.nan,
            link=st.link if st.link != "waiting" else "lost",
            link_state=st.link,
            link_out=st.link_out,
            link_trips=st.link_trips,
            delay_s=link_dict(self.config.link),
            theta_rad=st.theta_rad,
            tracking_error_rad=st.ref[0] - st.theta_rad,
            pair_error_rad=pair,
            tau_hat_nm=st.tau_hat_nm,
            estimates_nm=dict(st.bank.estimates),
            delta_p_bar=st.delta_p_bar,
            fade=st.fade,
            arming=st.arming.state,
            arming_why=st.arming.why,
            arming_changes=st.arming.changes,
            controller=st.side.controller,
            observer=st.side.observer,
            scenario=self.scenario_name,
            wall=self.wall_name,
            scenario_time_s=now - self.scenario_t0,
            scenario_remaining_s=(self.scenario_duration - (now - self.scenario_t0))
            if math.isfinite(self.scenario_duration)
            else None,
            samples_received=self.link.received,
            sample_drops=dict(self.link.drops),
            samples_lost_emulated=self.link.line.lost,
            requests_ok=self.requests_ok,
            request_drops=dict(self.request_drops),
            observer_resets=st.observer_resets,
            catch_ups=st.catch_ups,
            ref_limited=st.ref_limited,
            coupling=st.coupling_params.kind,
            energy=st.coupling.energy.as_dict(),
            peer_coupling=COUPLINGS[st.peer_coupling] if 0 <= st.peer_coupling < len(COUPLINGS) else None,
            coupling_mismatch=st.coupling_mismatch,
            refused=self.link.refused,
            recording=self.recorder.status() if self.recorder is not None else None,
        ).to_wire()

    def run(self) -> int:
        """Open the session, run until SIGINT/SIGTERM or :attr:`stop_event`, close everything."""
        sys.setswitchinterval(2e-4)  # keep GIL hand-offs to the network threads short
        session = open_session(self.zconf)
        try:
            if self._side_is_live(session):
                log.error(
                    "teleop %s: a %s of rig %r is already running and reachable (`teleop status --rig %s` shows "
                    "it); two would both drive the %s. Stop that one first, or give this one its own rig "
                    "(--rig NAME, and its own --listen port)",
                    self.side,
                    self.side,
                    self.rig,
                    self.rig,
                    "slave" if self.side == "master" else "master",
                )
                return 3
            return self._run(session)
        finally:
            session.close()

    def _side_is_live(self, session: Any) -> bool:
        """Whether another station of this side of this rig is already running and reachable.

        Only a live rig is asked about (the peer's token is seen once the session has connected, up
        to 3 s). The peer is asked, one hop away, whether it hears this side now: its count of
        samples let in grows while another station of this side publishes (this one has published
        nothing yet; the emulated delay is applied after that count, so a station stopped a moment
        ago stops it at once). A station of this side that is reachable but does not publish (its
        loop stalled) shows its token: seen, it is asked about again 2 s later (a station killed a
        moment ago may still be seen once)."""
        key = keys.alive(self.rig, self.side)
        peer_side = "slave" if self.side == "master" else "master"
        peer = keys.alive(self.rig, peer_side)

        def seen(timeout_s: float, which: str = key) -> bool:
            try:
                return any(r.ok is not None for r in session.liveliness().get(which, timeout=timeout_s))
            except Exception:
                return False

        def heard() -> int | None:
            reply = ask(session, self.rig, peer_side, "status")
            n = reply.data.get("samples_received") if reply.ok else None
            return n if isinstance(n, int) and not isinstance(n, bool) else None

        end = self.clock.now() + 3.0
        while self.clock.now() < end and not self.stop_event.is_set():
            try:
                if list(session.info.peers_zid()) or list(session.info.routers_zid()):
                    break
            except Exception:
                break
            self.stop_event.wait(0.05)
        if not seen(0.5, peer):  # no live peer yet (the two are starting together): nothing to fight over
            return False
        before = heard()
        if before is not None and not self.stop_event.wait(0.3):  # three refreshes of its status
            after = heard()
            if after is not None and after > before:
                return True
        if not seen(0.5):
            return False
        return not self.stop_event.wait(2.0) and seen(1.0)

    def _run(self, session: Any) -> int:
        rig, side = self.rig, self.side
        pub = session.declare_publisher(
            keys.outbound(rig, side),
            express=True,
            priority=zenoh.Priority.REAL_TIME,
            congestion_control=zenoh.CongestionControl.DROP,
        )
        tpub = session.declare_publisher(keys.telemetry(rig, side), congestion_control=zenoh.CongestionControl.DROP)
        sub = session.declare_subscriber(keys.inbound(rig, side), self.link.on_sample)
        announced: list[Any] = []

        def announce() -> None:
            """(Own thread, normal scheduling) once the loop has ticked, so a status query then has
            every key. Not from the loop itself: Zenoh's callback threads are created by the
            declaring thread and would inherit the loop's SCHED_FIFO."""
            while not self._ticked.wait(0.1):
                if self.stop_event.is_set():
                    return
            announced.append(session.declare_queryable(keys.control(rig, side), self._on_query))
            announced.append(session.declare_queryable(keys.info(rig, side), self._on_query))
            announced.append(session.liveliness().declare_token(keys.alive(rig, side)))

        self._events_pub = session.declare_publisher(keys.events(rig, side))
        if self.record_path:
            self.recorder = Recorder(
                self.record_path,
                header([side], as_dict(self.config), self.period_s, "station", rig),
                process=True,
                overwrite=self.overwrite,
            )
        threads = [
            threading.Thread(target=announce, name="announce", daemon=True),
            threading.Thread(target=self._control_thread, name="control", daemon=True),
            threading.Thread(
                target=publish_telemetry,
                name="telemetry",
                daemon=True,
                args=(side, self.period_s, self._telemetry_q, tpub, self.snapshot, self._set_timing),
            ),
        ]
        for th in threads:
            th.start()
        try:
            self._loop(pub)
        finally:
            self.stop_event.set()
            self._telemetry_q.put(None)
            self._queries.put((-1, 0, None, None))  # ahead of everything: stop the control thread
            for th in threads:
                th.join(timeout=2.0)
            if self.recorder is not None:
                self.recorder.close()
                if self.recorder.error:
                    log.warning("teleop %s: %s", side, self.recorder.error)
            for entity in (*announced, sub, tpub, pub, self._events_pub):
                try:
                    entity.undeclare()
                except Exception:
                    pass
            self._events_pub = None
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
        # Load the linear algebra before the switch: scipy's bundled OpenBLAS starts its worker
        # threads when it is imported, and threads created by a SCHED_FIFO thread inherit its
        # policy. Imported later (a filter's first discretisation runs in the loop), two stations'
        # spinning workers at FIFO 50 starved both machines' cores for good (found as root, 2 cores).
        import scipy.linalg  # noqa: F401

        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
            self.scheduling = f"fifo:{self.rt_priority}"
        except (AttributeError, PermissionError, OSError) as err:
            log.warning(
                "teleop %s: real-time priority %d not available (%s); running with normal scheduling",
                self.side,
                self.rt_priority,
                err,
            )

    def _ticks(self, pub: Any) -> None:
        dt = self.period_s
        clock = self.clock
        self.timer = timer = LoopTimer(clock, dt)
        self.t_start = clock.now()
        self.plant.connect()
        self.start_scenario(self._initial_scenario, None, self.t_start)
        st = self.station
        self.perform("prepare", {"dt": dt})
        ticklog = self.ticklog if self.recorder is not None else None
        drops_seen = 0
        record = Record()
        self.link.publisher = pub
        driver = Driver(st, self.plant, self.link, record, ticklog)
        late: list[float] = []  # loop timing, telemetry only
        compute: list[float] = []
        batch = max(1, int(round(1.0 / (TELEMETRY_HZ * dt))))
        status_every = max(1, int(round(0.1 / dt)))  # live fields at 10 Hz
        gc_every = max(1, int(round(1.0 / dt)))
        n = 0
        stall_s = self.config.watchdog.timeout_margin_s + dt  # longer without a tick: an outage
        last_now = clock.now()
        while not self.stop_event.is_set():
            now = timer.wait()
            if now - last_now > stall_s:  # this process was stopped or starved: the peer's
                self.perform("on_stall", {"now_s": now})  # samples meanwhile are not fresh: nothing may jump
                self.event("watchdog", {"stalled_s": now - last_now}, now)
            last_now = now
            letter = self.mailbox.take()
            if letter is not None:
                letter.deliver(self.apply, now)
            if now - self.scenario_t0 > self.scenario_duration:
                self.start_scenario("manual", self.wall_name or None, now)
            driver.tick(n, now, dt, now - self.t_start)
            if st.machine.transitions:  # the link's transitions, each one event (no list built per tick)
                for change in st.machine.take():
                    self.event("link", change.as_dict(), now)
                    log.info("teleop %s: %s", self.side, link_line(self.side, change.dst, change.why, change.trips))
            if st.arming.transitions:
                for step in st.arming.take():
                    self.event("arming", step.as_dict(), now)
                    (log.warning if step.dst == "disarmed" else log.info)(
                        "teleop %s: %s", self.side, arming_line(self.side, step.dst, step.why)
                    )
            if self.link.door.events:  # a clock re-learnt, a restarted peer: one line each
                for line in self.link.door.events:
                    log.warning("teleop %s: %s", self.side, line)
                    self.event("door", {"text": line}, now)
                self.link.door.events.clear()
            late.append(now - timer.deadline)
            compute.append(timer.last_compute_s)  # the previous tick's
            n += 1
            if n % gc_every == 0:
                gc.collect(0)
            if n % status_every == 0 or not self.status:
                self.status = self._status(now)
            if n == 1:  # the first tick is done: now answer and be seen
                self._ticked.set()
            if n % batch == 0:
                ticks = record.take()
                self._telemetry_q.put((ticks, late, compute))
                if ticklog is not None and self.recorder is not None:
                    self.recorder.put_ticks(self.side, ticks, (late, compute), ticklog.take())
                late, compute = [], []
            if n % gc_every == 0:
                drops = sum(self.link.drops.values())
                if drops != drops_seen:
                    self.event("drops", dict(self.link.drops), now)
                    drops_seen = drops
            timer.done()


#: The entry-point group a package names its plants in (``[project.entry-points."teleop.plants"]``).
PLANT_GROUP = "teleop.plants"


def plant_names() -> list[str]:
    """The plants installed packages offer by name (the :data:`PLANT_GROUP` entry points)."""
    from importlib.metadata import entry_points

    return sorted(ep.name for ep in entry_points(group=PLANT_GROUP))


def load_plant_factory(spec: str) -> PlantFactory:
    """A plant's name (an entry point of :data:`PLANT_GROUP`, e.g. ``daq-example``) or
    ``module:Factory`` -> the callable, or a :class:`ConfigError` saying what is wrong."""
    import importlib
    from importlib.metadata import entry_points

    if ":" not in spec:
        found = [ep for ep in entry_points(group=PLANT_GROUP) if ep.name == spec]
        if not found:
            names = ", ".join(plant_names()) or "none installed"
            raise ConfigError("plant", f"{spec!r} is neither an installed plant ({names}) nor module:Factory")
        spec = found[0].value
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


#: Why a link changed, in words (:class:`bilateral.linkstate.Transition` ``why``).
_WHY = {
    "fresh": "its samples arrive fresh",
    "stale": "its samples went stale",
    "stalled": "this station's loop stalled",
}


def link_line(side: str, state: str, why: str, trips: int) -> str:
    """What a station says when its link changes (one line on stderr)."""
    peer = "slave" if side == "master" else "master"
    reason = _WHY.get(why, why)
    if state == "ok":
        return f"linked to the {peer}: {reason}"
    if state == "lost":
        then = "the reflected force fades out" if side == "master" else "holding where the master last was"
        return f"link to the {peer} lost: {reason} (trip {trips}); {then}"
    return f"waiting for the {peer}: {reason}"


def arming_line(side: str, state: str, why: str) -> str:
    """What a station says when its arming state changes (one line on stderr)."""
    if state == "armed":
        return f"armed: the arms are coupled ({why})"
    if state == "aligning":
        how = "the slave glides onto the master's angle" if side == "slave" else "waiting for the slave to align"
        return f"aligning ({why}): {how}; the operator is shown no force"
    then = "holding where it is" if side == "slave" else "the reflected force fades out"
    return f"disarmed: {why}; {then} (teleop arm couples them again)"


def run_station(
    side: str,
    config: SimConfig,
    rig: str,
    rate_hz: float,
    zconf: zenoh.Config,
    scenario: str = "manual",
    rt_priority: int = 0,
    plant_factory: PlantFactory = simulated_plant,
    record: str = "",
    overwrite: bool = False,
    spin_s: float | None = None,
) -> int:
    """Entry point of ``teleop master`` / ``teleop slave``: run until SIGINT or SIGTERM."""
    from services import kernels_env

    kernels_env.one_blas_thread()  # a filter's expm (at a gains change) leaves no thread spinning beside the loop
    rt = StationRuntime(
        side, config, rig, rate_hz, zconf, scenario, rt_priority, plant_factory, record, overwrite, spin_s
    )
    stop_on_signals(rt.stop_event)
    log.info("teleop %s: rig %r, %g Hz, scenario %s", side, rig, rate_hz, scenario)
    peer = "slave" if side == "master" else "master"
    try:
        listen = ", ".join(json.loads(zconf.get_json("listen/endpoints"))) or "nothing"
        connect = ", ".join(json.loads(zconf.get_json("connect/endpoints"))) or "no endpoint (scouting)"
    except Exception:
        listen = connect = "the configuration file's endpoints"
    log.info("teleop %s: listening on %s; waiting for the %s (connecting to %s)", side, listen, peer, connect)
    chosen = config.master if side == "master" else config.slave
    warning = observer_warning(chosen.controller, chosen.observer)
    if warning:
        log.warning("teleop %s: %s", side, warning)
    code = rt.run()
    log.info("teleop %s: stopped", side)
    return code
