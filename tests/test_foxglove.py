"""`teleop foxglove` against real stations on loopback, read by a plain websocket client speaking the
Foxglove WebSocket protocol (foxglove.sdk.v1, the SDK server's subprotocol): what Foxglove itself does
when it connects."""

from __future__ import annotations

import contextlib
import json
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from typing import Any

import pytest

from protocol.client import ask
from services.recording import SCHEMAS
from services.testbed.rig import PATIENCE, ROOT, free_port, running_rig, wait_until

pytestmark = pytest.mark.network

jsonschema = pytest.importorskip("jsonschema", reason="the jsonschema package is not installed")
pytest.importorskip("foxglove", reason="the foxglove-sdk package is not installed (pip install -e '.[test]')")
ws_sync = pytest.importorskip("websockets.sync.client", reason="the websockets package is not installed")


class FoxgloveClient:
    """The client side of the Foxglove WebSocket protocol: channels advertised, subscriptions, parameters."""

    def __init__(self, url: str) -> None:
        protocols = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
        self.ws = ws_sync.connect(url, subprotocols=protocols, max_size=None, open_timeout=10 * PATIENCE)
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> advertised channel
        self.info: dict[str, Any] = {}
        self.messages: dict[int, list[tuple[int, bytes]]] = {}  # subscription id -> (log time, payload)
        self.replies: list[dict[str, Any]] = []
        self.status: list[dict[str, Any]] = []

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                m = self.ws.recv(timeout=max(0.01, end - time.monotonic()))
            except TimeoutError:
                return
            if isinstance(m, bytes):
                assert m[0] == 0x01, m[:1]  # message data
                sub, log_ns = struct.unpack_from("<IQ", m, 1)
                self.messages.setdefault(sub, []).append((log_ns, m[13:]))
                continue
            msg = json.loads(m)
            op = msg.get("op")
            if op == "serverInfo":
                self.info = msg
            elif op == "advertise":
                for ch in msg["channels"]:
                    self.channels[ch["topic"]] = ch
            elif op == "parameterValues":
                self.replies.append(msg)
            elif op == "status":
                self.status.append(msg)

    def send(self, **msg: Any) -> None:
        self.ws.send(json.dumps(msg))

    def parameters(self, request_id: str, names: list[str] | None = None) -> dict[str, Any]:
        self.send(op="getParameters", parameterNames=names or [], id=request_id)
        return self.reply(request_id)

    def set_parameters(self, request_id: str, **values: Any) -> dict[str, Any]:
        params = [{"name": k.replace("__", "."), "value": v} for k, v in values.items()]
        self.send(op="setParameters", parameters=params, id=request_id)
        return self.reply(request_id)

    def reply(self, request_id: str) -> dict[str, Any]:
        def got() -> dict[str, Any] | None:
            self.pump(0.2)
            return next((r for r in self.replies if r.get("id") == request_id), None)

        r = wait_until(got, 20.0, 0.0, f"the parameterValues reply {request_id}")
        return {p["name"]: p.get("value") for p in r["parameters"]}

    def close(self) -> None:
        self.ws.close()


@contextlib.contextmanager
def foxglove_server(rig: Any) -> Iterator[tuple[int, subprocess.Popen[str]]]:
    port = free_port()
    p = subprocess.Popen(
        [sys.executable, "-m", "services.cli", "foxglove", "--port", str(port), *rig.tool_args()],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert p.stdout is not None
        line = p.stdout.readline()
        assert f"ws://127.0.0.1:{port}" in line, line
        yield port, p
    finally:
        p.terminate()
        out, _ = p.communicate(timeout=15)
        p.captured = line + out  # type: ignore[attr-defined]
        assert p.returncode == 0, out
        assert "Traceback" not in out, out


def test_foxglove_sees_the_live_rig_and_sets_a_gain_the_station_reports() -> None:
    with running_rig() as (rig, s), foxglove_server(rig) as (port, proc):
        fg = FoxgloveClient(f"ws://127.0.0.1:{port}")
        try:
            fg.pump(0.5)
            assert "parameters" in fg.info.get("capabilities", []), fg.info
            wanted = ("/master/state", "/slave/state", "/master/status", "/slave/status", "/master/sent", "/scene")
            wait_until(lambda: (fg.pump(0.2), all(t in fg.channels for t in wanted))[1], 20.0, 0.0, "the channels")

            # the same topic and schema as a recording's
            state = fg.channels["/slave/state"]
            assert state["schemaName"] == "teleop.State" and state["encoding"] == "json"
            assert json.loads(state["schema"]) == SCHEMAS["teleop.State"]
            assert fg.channels["/scene"]["schemaName"] == "foxglove.SceneUpdate"

            fg.send(op="subscribe", subscriptions=[{"id": 7, "channelId": state["id"]}])
            wait_until(lambda: (fg.pump(0.2), len(fg.messages.get(7, [])) >= 20)[1], 20.0, 0.0, "slave state messages")
            msgs = fg.messages[7]
            for _, payload in msgs[:20]:
                jsonschema.validate(json.loads(payload), json.loads(state["schema"]))
            first = json.loads(msgs[0][1])
            assert abs(first["theta_rad"]) < 1.0 and isinstance(first["tick"], int)
            stamps = [ns for ns, _ in msgs]
            # stamped on the wall clock (nanoseconds since 1970), not on a clock since boot: within a day of now
            wall_now_s = time.time()
            assert stamps == sorted(stamps) and abs(stamps[-1] / 1e9 - wall_now_s) < 86_400.0
            print(f"{len(msgs)} /slave/state messages, first {first['theta_rad']:+.4f} rad")

            # the parameters are the stations' own values
            params = fg.parameters("get-1")
            before = {f["name"]: f["value"] for f in ask(s, rig.name, "slave", "gains.show").data["fields"]}
            assert params["slave.lambda"] == before["lambda"] and params["master.lambda"] > 0
            assert params["coupling"] == "direct" and params["network.m2s_delay_ms"] == 0.0
            # a gain changed from Foxglove, which the station then reports
            after = fg.set_parameters("set-1", slave__lambda=7.0)
            shown = {f["name"]: f["value"] for f in ask(s, rig.name, "slave", "gains.show").data["fields"]}
            assert shown["lambda"] == 7.0 and after["slave.lambda"] == 7.0
            # a rejected one comes back as the unchanged value, the station keeps its own, a warning says why
            after = fg.set_parameters("set-2", slave__lambda=-5.0)
            shown = {f["name"]: f["value"] for f in ask(s, rig.name, "slave", "gains.show").data["fields"]}
            assert shown["lambda"] == 7.0 and after["slave.lambda"] == 7.0
            wait_until(lambda: (fg.pump(0.2), fg.status)[1], 10.0, 0.0, "a status message")
            assert "refused" in fg.status[-1]["message"] and "lambda" in fg.status[-1]["message"], fg.status
            # a client's hostile values: each refused, the stations unchanged, the server up
            for i, bad in enumerate(({"slave__lambda": "abc"}, {"slave__lambda": [1, 2]}, {"slave__lambda": True},
                                     {"slave__lambda": 1e308}, {"nosuch__gain": 1.0}, {"coupling": "nope"},
                                     {"network__loss": 5.0}, {"network__m2s_delay_ms": -1.0})):  # fmt: skip
                after = fg.set_parameters(f"bad-{i}", **bad)
                assert after["slave.lambda"] == 7.0 and after["coupling"] == "direct", (bad, after)
                assert after["network.loss"] == 0.0 and after["network.m2s_delay_ms"] == 0.0, (bad, after)
                assert "nosuch.gain" not in after
            shown = {f["name"]: f["value"] for f in ask(s, rig.name, "slave", "gains.show").data["fields"]}
            assert shown["lambda"] == 7.0
            # the network emulation in ms, as a person types it; SI at the stations
            after = fg.set_parameters("set-3", network__m2s_delay_ms=40.0)
            assert after["network.m2s_delay_ms"] == pytest.approx(40.0)
            assert ask(s, rig.name, "slave", "delay.show").data["m2s_s"] == pytest.approx(0.04)
        finally:
            fg.close()
    assert "refused" in proc.captured  # type: ignore[attr-defined]


def test_demo_with_foxglove_serves_the_rig_and_takes_a_gain() -> None:
    """`teleop demo --foxglove`, as the README says: live state in Foxglove's protocol, a gain set from it."""
    import signal
    import uuid

    mp, sp, fp, rig = free_port(), free_port(), free_port(), "fg-" + uuid.uuid4().hex[:6]
    demo = subprocess.Popen(
        [sys.executable, "-m", "services.cli", "demo", "--no-dashboard", "--foxglove", "--foxglove-port", str(fp),
         "--rig", rig, "--master-port", str(mp), "--slave-port", str(sp)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    fg = None
    try:
        assert demo.stdout is not None
        printed = "".join(demo.stdout.readline() for _ in range(3))
        assert f"ws://127.0.0.1:{fp}" in printed, printed

        def connected() -> FoxgloveClient | None:
            try:
                return FoxgloveClient(f"ws://127.0.0.1:{fp}")
            except OSError:
                return None

        fg = wait_until(connected, 30.0, 0.5, "the demo's Foxglove server")
        wait_until(lambda: (fg.pump(0.2), "/master/state" in fg.channels)[1], 30.0, 0.0, "the master's state channel")
        fg.send(op="subscribe", subscriptions=[{"id": 1, "channelId": fg.channels["/master/state"]["id"]}])
        wait_until(lambda: (fg.pump(0.2), len(fg.messages.get(1, [])) >= 5)[1], 20.0, 0.0, "master state messages")
        assert "theta_rad" in json.loads(fg.messages[1][-1][1])
        after = fg.set_parameters("demo-1", master__rho1=12.0)
        assert after["master.rho1"] == 12.0
        tools = ["--rig", rig, "--connect", f"tcp/127.0.0.1:{mp}", "--connect", f"tcp/127.0.0.1:{sp}"]
        r = subprocess.run(
            [sys.executable, "-m", "services.cli", "gains", "show", "--side", "master", "--json", *tools],
            cwd=ROOT, capture_output=True, text=True,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        shown = {f["name"]: f["value"] for f in json.loads(r.stdout)["master"]["fields"]}
        assert shown["rho1"] == 12.0
    finally:
        if fg is not None:
            fg.close()
        demo.send_signal(signal.SIGTERM)
        out, _ = demo.communicate(timeout=20)
        assert demo.returncode == 0, out
        assert "Traceback" not in out, out
