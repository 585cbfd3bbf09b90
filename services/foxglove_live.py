"""`teleop foxglove`: a live rig in Foxglove, through the Foxglove WebSocket protocol (foxglove-sdk).

What a recording holds, live, on the same topics and schemas as the MCAP files (the
:class:`services.bag.BagRecorder` that writes `teleop record`'s files feeds this server instead):
``/master/state`` and ``/slave/state`` (every tick), ``/master/sent`` and ``/slave/sent`` (every control
sample), ``/events`` and ``/requests``; beside them each station's status (``/master/status``,
``/slave/status``: link, coupling, scenario, delay) and the rig as a 3D scene (``/scene``: both arms,
the wall, the estimated and true torques as arrows).

Run-time gains, the network emulation and the coupling are Foxglove parameters (``master.lambda``,
``network.m2s_delay_ms``, ``coupling``, ...). A change is sent to the stations as `teleop gains set`,
`teleop delay set` and `teleop coupling set` send it, and the stations validate it exactly as they do
those: what comes back is always the stations' value, so a rejected change shows as the parameter's
unchanged value, with a warning in Foxglove's problems panel and a log line saying why.

The server listens on 127.0.0.1 unless told otherwise (the protocol has no authentication).
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from typing import Any

from foxglove.websocket import ServerListener

from protocol import keys
from protocol.client import Presence, ask, set_delay, switch_coupling
from protocol.status import StationStatus
from services.bag import BagRecorder
from services.recording import SCHEMAS, TOPICS, encode
from services.zenoh_setup import undeclare_all

log = logging.getLogger("teleop.foxglove")

#: Each station's status, as its own channel (the keys of :class:`protocol.status.StationStatus`).
STATUS_SCHEMA = {
    "type": "object",
    "properties": {f.name: {} for f in StationStatus.__dataclass_fields__.values()},
}
#: The network-emulation parameters: name -> (delay.set key, factor from the parameter to SI).
NETWORK = {
    "network.m2s_delay_ms": ("m2s_s", 1e-3),
    "network.s2m_delay_ms": ("s2m_s", 1e-3),
    "network.jitter_ms": ("jitter_s", 1e-3),
    "network.loss": ("loss", 1.0),
}
SCENE_HZ = 20.0
_ARM_X = {"master": -0.35, "slave": 0.35}  # the dashboard's geometry: pulleys 0.7 m apart, 0.2 m links
_LINK_M = 0.2


class _Sink:
    """Where the :class:`BagRecorder` puts messages: one Foxglove channel per topic, JSON with the
    recordings' JSON Schemas; log times on the wall clock (Foxglove's time axis)."""

    def __init__(self, context: Any) -> None:
        import foxglove

        self._fg = foxglove
        self._context = context
        self._channels: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._offset_ns = time.time_ns() - time.monotonic_ns()

    def channel(self, topic: str, schema_name: str, schema: dict[str, Any]) -> Any:
        with self._lock:
            ch = self._channels.get(topic)
            if ch is None:
                ch = self._channels[topic] = self._fg.Channel(
                    topic,
                    schema=self._fg.Schema(name=schema_name, encoding="jsonschema", data=json.dumps(schema).encode()),
                    message_encoding="json",
                    context=self._context,
                )
            return ch

    def put(self, topic: str, log_ns: int, msg: dict[str, Any]) -> None:
        name = TOPICS.get(topic, "teleop.Event")
        self.channel(topic, name, SCHEMAS[name]).log(encode(msg), log_time=log_ns + self._offset_ns)


class Bridge:
    """The rig's Zenoh traffic into a Foxglove server, and Foxglove's parameters back to the rig."""

    def __init__(self, session: Any, rig: str, context: Any) -> None:
        self.session, self.rig = session, rig
        self.sink = _Sink(context)
        self.bag = BagRecorder(self.sink)
        self.server: Any = None
        self._latest: dict[str, dict[str, float]] = {"master": {}, "slave": {}}
        self._lock = threading.Lock()
        self.rejected: list[str] = []  # every refused parameter change, with the station's reason

    # ----- from the rig -----
    def on_telemetry(self, zs: Any) -> None:
        tm = self.bag.on_telemetry(zs)  # the recordings' /<side>/state, and the batch decoded once
        if tm is None:
            return  # malformed: counted by the bag
        last = {k: float(v[-1]) for k, v in tm.channels.items() if len(v)}
        with self._lock:
            self._latest[tm.side] = last
        self.sink.put(f"/{tm.side}/status", time.monotonic_ns(), dict(tm.status))

    def scene(self) -> Any:
        """The rig's 3D scene from the newest telemetry (arms, wall, torque arrows)."""
        from foxglove.messages import (
            ArrowPrimitive,
            Color,
            CubePrimitive,
            Pose,
            Quaternion,
            SceneEntity,
            SceneUpdate,
            TextPrimitive,
            Vector3,
        )

        from bilateral.environment import WallParams

        def rot(a: float) -> Quaternion:
            return Quaternion(x=0.0, y=0.0, z=math.sin(a / 2), w=math.cos(a / 2))

        with self._lock:
            latest = {s: dict(v) for s, v in self._latest.items()}
        entities = []
        rgb = {"master": (0.24, 0.47, 0.86), "slave": (0.86, 0.27, 0.24)}
        for side, x in _ARM_X.items():
            th = latest[side].get("theta_rad", 0.0)
            th = th if math.isfinite(th) else 0.0
            c, s = math.cos(th), math.sin(th)
            arrows = []
            for i, (key, alpha) in enumerate((("tau_hat_nm", 1.0), ("tau_ext_nm", 0.5))):
                tau = latest[side].get(key, math.nan)
                if not math.isfinite(tau) or abs(tau) < 1e-6:
                    continue
                # the load acts on the arm as -tau_d, along the tangent at the tip
                direction = th + (math.pi / 2 if -tau > 0 else -math.pi / 2)
                arrows.append(
                    ArrowPrimitive(
                        pose=Pose(
                            position=Vector3(x=x + _LINK_M * c, y=_LINK_M * s, z=0.02 * i), orientation=rot(direction)
                        ),
                        shaft_length=min(0.3, 0.15 * abs(tau)),
                        shaft_diameter=0.006,
                        head_length=0.02,
                        head_diameter=0.015,
                        color=Color(r=rgb[side][0], g=rgb[side][1], b=rgb[side][2], a=alpha),
                    )
                )
            entities.append(
                SceneEntity(
                    frame_id="rig",
                    id=side,
                    cubes=[
                        CubePrimitive(
                            pose=Pose(
                                position=Vector3(x=x + _LINK_M / 2 * c, y=_LINK_M / 2 * s, z=0.0), orientation=rot(th)
                            ),
                            size=Vector3(x=_LINK_M, y=0.02, z=0.02),
                            color=Color(r=rgb[side][0], g=rgb[side][1], b=rgb[side][2], a=1.0),
                        )
                    ],
                    arrows=arrows,
                    texts=[
                        TextPrimitive(
                            pose=Pose(position=Vector3(x=x, y=-0.08, z=0.0), orientation=rot(0.0)),
                            billboard=True,
                            font_size=14.0,
                            scale_invariant=True,
                            color=Color(r=1.0, g=1.0, b=1.0, a=1.0),
                            text=f"{side} {math.degrees(th):+.2f}°",
                        )
                    ],
                )
            )
        w = math.radians(WallParams().theta_w_deg)
        wx, wy = _ARM_X["slave"] + _LINK_M * math.cos(w), _LINK_M * math.sin(w) + 0.01
        entities.append(
            SceneEntity(
                frame_id="rig",
                id="wall",
                cubes=[
                    CubePrimitive(
                        pose=Pose(
                            position=Vector3(x=wx, y=wy, z=0.0),
                            orientation=rot(w + math.pi / 2),
                        ),
                        size=Vector3(x=0.12, y=0.005, z=0.06),
                        color=Color(r=0.5, g=0.5, b=0.5, a=1.0),
                    )
                ],
            )
        )
        return SceneUpdate(entities=entities)

    # ----- parameters -----
    def parameters(self) -> dict[str, Any]:
        """Every parameter with the stations' current value (a station that does not answer is left out)."""
        out: dict[str, Any] = {}
        for side in keys.SIDES:
            r = ask(self.session, self.rig, side, "gains.show", timeout_s=2.0)
            if r.ok:
                for f in r.data.get("fields", []):
                    if isinstance(f, dict) and isinstance(f.get("name"), str):
                        out[f"{side}.{f['name']}"] = float(f["value"])
        d = ask(self.session, self.rig, "slave", "delay.show", timeout_s=2.0)
        if d.ok:
            for name, (key, factor) in NETWORK.items():
                out[name] = float(d.data[key]) / factor
        c = ask(self.session, self.rig, "master", "coupling.show", timeout_s=2.0)
        if c.ok:
            out["coupling"] = str(c.data["coupling"])
        return out

    def set_parameters(self, changes: dict[str, Any]) -> dict[str, Any]:
        """Send each change to the stations; the stations' values afterwards (a refusal is logged)."""
        gains: dict[str, dict[str, float]] = {}
        link: dict[str, float] = {}
        for name, value in list(changes.items())[:64]:  # a client's list is hostile: bounded, typed, checked
            name = str(name)[:100]
            side, _, gain = name.partition(".")
            if isinstance(value, bool) or not isinstance(value, (int, float, str)):
                self._refuse(name, value, f"a {type(value).__name__} is not a value here")
                continue
            if name != "coupling" and (isinstance(value, str) or not math.isfinite(float(value))):
                self._refuse(name, value, "not a finite number")
                continue
            try:
                if name in NETWORK:
                    key, factor = NETWORK[name]
                    link[key] = float(value) * factor
                elif name == "coupling":
                    replies = switch_coupling(self.session, self.rig, str(value))
                    self._check(name, value, replies)
                elif side in keys.SIDES and gain:
                    gains.setdefault(side, {})[gain] = float(value)
                else:
                    self._refuse(name, value, "no such parameter")
            except (TypeError, ValueError):
                self._refuse(name, value, "not a number")
        if link:
            self._check("network", link, set_delay(self.session, self.rig, link))
        for side, values in gains.items():
            r = ask(self.session, self.rig, side, "gains.set", {"values": values})
            self._check(f"{side} gains", values, {side: r})
        return self.parameters()

    def _check(self, what: str, value: Any, replies: dict[str, Any]) -> None:
        for side, r in replies.items():
            if not r.ok:
                self._refuse(what, value, f"{side}: {r.error}")

    def _refuse(self, what: str, value: Any, why: str) -> None:
        line = f"{what} = {value!r} refused: {why}"
        self.rejected.append(line)
        log.warning("%s", line)
        if self.server is not None:
            from foxglove.websocket import StatusLevel

            self.server.publish_status(line[:500], StatusLevel.Warning)


class _Listener(ServerListener):
    """Foxglove's parameter requests, answered from the stations (callbacks on the server's thread)."""

    def __init__(self, bridge: Bridge) -> None:
        self.bridge = bridge

    def on_get_parameters(self, client: Any, param_names: list[str], request_id: str | None = None) -> list[Any]:
        return _as_parameters(self.bridge.parameters(), param_names)

    def on_set_parameters(self, client: Any, parameters: list[Any], request_id: str | None = None) -> list[Any]:
        try:
            changes = {p.name: p.get_value() for p in parameters}
            now = self.bridge.set_parameters(changes)
        except Exception as err:  # nothing a client sends may end the server: refused, said, unchanged
            self.bridge._refuse("parameters", "…", f"{type(err).__name__}: {err}")
            now = self.bridge.parameters()
        return _as_parameters(now, [])


def _as_parameters(values: dict[str, Any], names: list[str]) -> list[Any]:
    import foxglove

    return [foxglove.Parameter(k, value=v) for k, v in values.items() if not names or k in names]


def serve(session: Any, rig: str, host: str, port: int, stop: threading.Event, ready: Any = None) -> int:
    """Run the server until ``stop``; returns the port it listened on (``ready(port)`` once up)."""
    import foxglove
    from foxglove.channels import SceneUpdateChannel
    from foxglove.websocket import Capability

    context = foxglove.Context()
    bridge = Bridge(session, rig, context)
    server = foxglove.start_server(
        name=f"teleop rig {rig}",
        host=host,
        port=port,
        capabilities=[Capability.Parameters],
        server_listener=_Listener(bridge),
        context=context,
    )
    bridge.server = server
    scene = SceneUpdateChannel("/scene", context=context)
    presence = Presence(session, rig)
    subs = [
        session.declare_subscriber(keys.telemetry(rig), bridge.on_telemetry),
        session.declare_subscriber(keys.samples(rig, "m2s"), bridge.bag.on_sample),
        session.declare_subscriber(keys.samples(rig, "s2m"), bridge.bag.on_sample),
        session.declare_subscriber(keys.events(rig), bridge.bag.on_event),
    ]
    seen: set[str] = set()
    try:
        if ready is not None:
            ready(server.port)
        while not stop.is_set():
            scene.log(bridge.scene())
            alive = presence.sides()
            for side in sorted(alive ^ seen):
                log.info("%s station %s", side, "online" if side in alive else "gone")
            seen = alive
            stop.wait(1.0 / SCENE_HZ)
    finally:
        undeclare_all(subs)
        presence.close()
        server.stop()
    return int(server.port)
