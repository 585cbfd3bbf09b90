"""The dashboard trusts no peer: malformed replies and telemetry are counted, never fatal."""

from __future__ import annotations

import subprocess
import sys
import time
import uuid

import msgpack
import numpy as np
import pytest
import zenoh

from protocol import keys
from protocol.messages import Reply, Telemetry
from services.testbed.rig import ROOT, free_port, http_ok, wait_until

pytestmark = [pytest.mark.network]


def test_malformed_replies_and_telemetry_do_not_stop_the_dashboard() -> None:
    port, zport, rig = free_port(), free_port(), "hostile-" + uuid.uuid4().hex[:6]
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{zport}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    rogue = zenoh.open(conf)
    # a "master" that announces itself and answers gains.show with a field missing its group
    bad_fields = Reply(
        True, data={"controller": "fntsmc", "observer": "afob", "fields": [{"name": "lambda", "value": 8.0}]}
    ).encode()
    qbl = rogue.declare_queryable(keys.control(rig, "master"), lambda q: q.reply(q.key_expr, bad_fields))
    token = rogue.liveliness().declare_token(keys.alive(rig, "master"))
    dash = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.cli",
            "dashboard",
            "--port",
            str(port),
            "--rig",
            rig,
            "--connect",
            f"tcp/127.0.0.1:{zport}",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        wait_until(lambda: http_ok(port), 30.0, 0.2, "dashboard HTTP")
        t = np.arange(10, dtype=np.float32) * 0.005
        for k in range(40):  # a first batch with only a clock, garbage, a batch without t_s, then good ones
            rogue.put(
                keys.telemetry(rig, "master"),
                Telemetry("master", k, {"t_s": t + k * 0.05}, {}).encode()
                if k == 0
                else msgpack.packb({"t": "tm", "v": 1, "side": "master"})
                if k % 3 == 1
                else Telemetry("master", k, {"theta_rad": np.zeros(10, dtype=np.float32)}, {}).encode()
                if k % 3 == 2
                else Telemetry(
                    "master",
                    k,
                    {"t_s": t + k * 0.05, "theta_rad": np.full(10, 0.1, np.float32)},
                    {"scenario": "manual"},
                ).encode(),
            )
            time.sleep(0.05)
        time.sleep(3.0)  # the dashboard polls gains.show once a second
        assert dash.poll() is None, "the dashboard died of its peer's messages"
        assert http_ok(port)
    finally:
        dash.terminate()
        out, _ = dash.communicate(timeout=15)
        qbl.undeclare()
        token.undeclare()
        rogue.close()
    assert "Traceback" not in out, out
