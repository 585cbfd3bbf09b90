"""Recording's cost to the stations (``teleop bench recording``). Prints, asserts nothing.

Both stations at 1 kHz on loopback, first without and then with ``--record`` (each its own MCAP
file), in the same run: p99 period error and deadline misses per 10,000 ticks per station (the
baseline is the same rig without recording), the bytes per minute each station's file grows, and
the writer queue's high-water mark and drops.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from bench.loop import print_table, timing
from protocol.client import ask
from services.testbed.rig import running_rig


def run(rate_hz: float, seconds: float, record_dir: Path | None) -> tuple[list[dict[str, float]], dict[str, dict]]:
    extra: tuple[str, ...] = ("--rate-hz", str(rate_hz), "--scenario", "free-space")
    if record_dir is None:
        with running_rig(*extra) as (rig, s):
            time.sleep(1.0)
            return timing(rig, s, rate_hz, seconds), {}
    fm, fs = record_dir / "master.mcap", record_dir / "slave.mcap"
    rig_ctx = running_rig(*extra, slave_args=("--record", str(fs)))
    with rig_ctx as (rig, s):
        rig.procs["master"].terminate()
        rig.procs["master"].wait(10)
        rig.start("master", *extra, "--record", str(fm))
        t_end = time.monotonic() + 20
        while time.monotonic() < t_end and ask(s, rig.name, "master", "status").data.get("link") != "ok":
            time.sleep(0.2)
        time.sleep(1.0)
        before = {side: ask(s, rig.name, side, "status").data["recording"] for side in ("master", "slave")}
        t0 = time.monotonic()
        rows = timing(rig, s, rate_hz, seconds)
        span = time.monotonic() - t0
        after = {side: ask(s, rig.name, side, "status").data["recording"] for side in ("master", "slave")}
    rec = {
        side: {
            "bytes_per_min": (after[side]["bytes"] - before[side]["bytes"]) / span * 60.0,
            "high_water": after[side]["queue_high_water"],
            "dropped": after[side]["dropped"],
            "error": after[side]["error"],
        }
        for side in ("master", "slave")
    }
    return rows, rec


def main(quick: bool = False) -> int:
    seconds = 5.0 if quick else 20.0
    rate = 1000.0
    base, _ = run(rate, seconds, None)
    with tempfile.TemporaryDirectory() as d:
        rows, rec = run(rate, seconds, Path(d))
    print_table(base, f"1 kHz without --record (baseline), {seconds:g} s")
    print_table(rows, f"1 kHz with --record, {seconds:g} s")
    print("| station | file growth (MB/min) | writer queue high-water (batches) | dropped | error |")
    print("|---|---:|---:|---:|---|")
    for side, r in rec.items():
        print(f"| {side} | {r['bytes_per_min'] / 1e6:.2f} | {r['high_water']} | {r['dropped']} | {r['error'] or '–'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main("--quick" in sys.argv))
