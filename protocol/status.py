"""A station's status: what it answers to ``status`` and sends with every telemetry batch.

One definition, in SI units (seconds, radians, N m, bar; loss as a fraction): the station fills it,
``teleop status`` and the dashboard read it (and show milliseconds and degrees), and an offline
station is the same record with every field null. The README's table of keys is checked against
:data:`KEYS` by a test.
"""

from __future__ import annotations

import dataclasses
from typing import Any


def _f(doc: str) -> Any:
    return dataclasses.field(default=None, metadata={"doc": doc})


@dataclasses.dataclass
class StationStatus:
    """Every key of a station's status, with what it means (the README's table)."""

    online: bool = dataclasses.field(default=False, metadata={"doc": "the station's liveliness token is visible"})
    side: Any = _f("master or slave")
    rig: Any = _f("the rig's name")
    uptime_s: Any = _f("time since the loop started")
    t_start_mono: Any = _f("the station's monotonic clock when its loop started (telemetry times are from it)")
    rate_hz: Any = _f("achieved loop rate over the last 2 s")
    rate_target_hz: Any = _f("the configured loop rate")
    ticks: Any = _f("ticks run")
    deadline_misses: Any = _f("ticks whose work ended after the next deadline, since start")
    period_error_p50_s: Any = _f("median lateness of a tick against its deadline, last 2 s")
    period_error_p99_s: Any = _f("99th percentile of it")
    period_error_max_s: Any = _f("the largest, last 2 s")
    compute_p50_s: Any = _f("median compute time of a tick, last 2 s")
    compute_max_s: Any = _f("the largest, last 2 s")
    scheduling: Any = _f("normal, or fifo:PRIORITY under SCHED_FIFO")
    kernels: Any = _f("how the tick runs: python (the kernels as plain Python), or compiled (TELEOP_KERNELS=compiled)")
    spin_us: Any = _f(
        "the busy-wait before each deadline [µs]: learnt from this machine's wake-ups "
        "(at most 200 µs and 5 % of the period), or --spin-us"
    )
    rtt_s: Any = _f("measured round-trip time (null before the first echo)")
    clock_offset_s: Any = _f(
        "the peer's clock minus this station's, estimated from the echoes (shortest round trip of the last 2 s)"
    )
    sample_age_s: Any = _f("how old the peer's newest sample is, on this station's clock (emulated delay included)")
    link: Any = _f("ok or lost: the direction this station receives (watchdog state)")
    link_state: Any = _f("the same, with waiting before the first sample")
    link_out: Any = _f(
        "the direction it sends, as the peer's receiver reports it: ok, lost, or unknown while nothing fresh comes back"
    )
    link_trips: Any = _f("how often the watchdog saw the link lost, since start")
    delay_s: Any = _f("the configured emulation: {m2s_s, s2m_s, jitter_s} and loss as a fraction")
    theta_rad: Any = _f("the arm's angle")
    tracking_error_rad: Any = _f("this station's own reference minus its angle")
    pair_error_rad: Any = _f("theta_m - theta_s as seen here")
    tau_hat_nm: Any = _f("the selected external-torque estimate")
    estimates_nm: Any = _f("all three observers' estimates {afob, ndo, rtob}")
    delta_p_bar: Any = _f("the commanded pressure difference")
    fade: Any = _f("master: the reflected force's fade factor 0..1")
    arming: Any = _f("disarmed, aligning or armed: whether the arms are coupled (teleop arm)")
    arming_why: Any = _f("why the arming state is what it is (the watchdog's reason after a disarm)")
    arming_changes: Any = _f("arming transitions since start (a reply to arm or disarm gives the count it made)")
    controller: Any = _f("the law driving the arm")
    observer: Any = _f("the estimate fed to it")
    scenario: Any = _f("the running scenario")
    wall: Any = _f("its wall preset (empty for the scenario's own)")
    scenario_time_s: Any = _f("time since it started")
    scenario_remaining_s: Any = _f("time left (null for a scenario without an end)")
    samples_received: Any = _f("peer samples the door let in")
    sample_drops: Any = _f("peer samples dropped, by reason")
    samples_lost_emulated: Any = _f("samples the emulated loss dropped")
    requests_ok: Any = _f("control requests applied or answered")
    request_drops: Any = _f("control requests refused, by reason")
    observer_resets: Any = _f("observers restarted after a non-finite estimate")
    catch_ups: Any = _f("ticks the slave's reference was held to the master's pace (samples delivered in a burst)")
    ref_limited: Any = _f("ticks the position reference was held to the rate cap or the workspace")
    coupling: Any = _f("this station's coupling")
    peer_coupling: Any = _f("the coupling the peer's samples carry")
    coupling_mismatch: Any = _f("whether the two differ")
    energy: Any = _f(
        "{e_in_j, e_out_j, w_j, pc_dissipated_j}: energy into / out of the channel at this port, "
        "the passivity observer W, the PC's dissipation"
    )
    refused: Any = _f("why the peer's samples are refused as a whole (an older schema version), else empty")
    recording: Any = _f("with --record: {file, dropped, queue_high_water, bytes, error}; null without")
    replay: Any = _f("true when a recording is re-published as this station (teleop replay --publish)")
    error: Any = _f("a station that is online but did not answer: why")
    disagreements: Any = _f("what the two stations should share but do not (teleop status adds it)")

    def to_wire(self) -> dict[str, Any]:
        """The status as the wire carries it (every key, null where unknown).

        A shallow copy: the station builds every nested value (a dict of numbers) for this status
        alone. ``dataclasses.asdict`` gave the same dict at 14 times the cost (80 against 6 µs, in
        the station's loop at 10 Hz)."""
        return {k: getattr(self, k) for k in KEYS}

    @classmethod
    def offline(cls) -> dict[str, Any]:
        """An offline station: every key, null, ``online`` false and ``link`` lost."""
        return {**cls().to_wire(), "link": "lost"}


#: Every status key, in order.
KEYS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(StationStatus))
#: What each key means (the README's table).
DOCS: dict[str, str] = {f.name: f.metadata["doc"] for f in dataclasses.fields(StationStatus)}
