"""The middle, fast and without processes: codec round-trips and rejection tables, keys, gain
assignments, the loop timer on a fake clock."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.sample import SEQ_MAX, Sample
from protocol import keys
from protocol.gains import GAINS, parse_assignments
from protocol.messages import (
    MAX_SAMPLE_BYTES,
    MESSAGES,
    SCHEMA_VERSION,
    ControlSample,
    DecodeError,
    Reply,
    Request,
    Telemetry,
)
from services.loop import LoopTimer, MonotonicClock

finite = st.floats(allow_nan=False, allow_infinity=False)


@given(
    seq=st.integers(0, SEQ_MAX),
    t=st.floats(-1e12, 1e12),
    theta=st.floats(-2 * math.pi, 2 * math.pi),
    omega=st.floats(-1e3, 1e3),
    tau=st.floats(-1e3, 1e3),
    echo=st.integers(-1, SEQ_MAX),
    hold=st.floats(0, 3600),
    epoch=st.integers(0, SEQ_MAX),
)
def test_control_sample_round_trips_exactly(seq, t, theta, omega, tau, echo, hold, epoch) -> None:  # type: ignore[no-untyped-def]
    c = Sample(
        seq,
        t,
        theta,
        omega,
        tau,
        echo,
        hold,
        3,
        abs(t) % 1e6,
        abs(omega),
        -tau,
        tau,
        theta,
        -omega,
        abs(tau),
        epoch,
        seq % 2,
    )
    payload = ControlSample.encode(c)
    assert len(payload) <= MAX_SAMPLE_BYTES
    assert ControlSample.decode(payload) == c  # floats travel as doubles: bit for bit


GOOD = ["cs", SCHEMA_VERSION, 5, 1.0, 0.1, 0.0, 0.0, -1, 0.0, 1, 0.01, 0.002, 0.3, -0.2, 0.087, 28.0, 0.2, 77, 1, 2]


@pytest.mark.parametrize(
    "index,value,reason",
    [
        (0, "xx", "wrong_tag"),
        (1, SCHEMA_VERSION + 1, "wrong_version"),
        (2, -1, "out_of_range"),
        (2, True, "bad_type"),
        (3, float("nan"), "non_finite"),
        (4, 7.0, "out_of_range"),
        (4, "0.1", "bad_type"),
        (5, float("inf"), "non_finite"),
        (6, 1e4, "out_of_range"),
        (7, -2, "out_of_range"),
        (8, -0.1, "out_of_range"),
        (9, 16, "out_of_range"),
        (9, 1.0, "bad_type"),
        (10, -0.1, "out_of_range"),
        (11, float("nan"), "non_finite"),
        (12, 1e5, "out_of_range"),
        (13, 1e4, "out_of_range"),
        (14, 7.0, "out_of_range"),
        (15, float("inf"), "non_finite"),
        (16, -0.1, "out_of_range"),
        (17, -1, "out_of_range"),
        (17, 2**53, "out_of_range"),
        (17, 1.5, "bad_type"),
        (18, 2, "out_of_range"),
        (18, True, "bad_type"),
        (19, 3, "out_of_range"),
        (19, -1, "out_of_range"),
        (19, 1.0, "bad_type"),
    ],
)
def test_control_sample_rejections(index: int, value: object, reason: str) -> None:
    bad = list(GOOD)
    bad[index] = value
    with pytest.raises(DecodeError) as err:
        ControlSample.decode(msgpack.packb(bad))
    assert err.value.reason == reason


def test_every_field_is_accepted_at_its_bounds_and_refused_a_hair_outside() -> None:
    """The decoder's fast path (one generated expression) and its slow path agree at every edge:
    each field's wire bounds pass, the next representable value beyond either is out_of_range, an
    integer where a float belongs is accepted as a float, and a bool never passes."""
    from bilateral.sample import FIELDS, INT_FIELDS, WIRE_RANGE

    for i, name in enumerate(FIELDS):
        lo, hi = WIRE_RANGE[name]
        is_int = name in INT_FIELDS
        edges = (int(lo), int(hi)) if is_int else (float(lo), float(hi))
        outside = (
            (int(lo) - 1, int(hi) + 1) if is_int else (math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf))
        )
        for v in edges:
            wire = list(GOOD)
            wire[2 + i] = v
            got = getattr(ControlSample.decode(msgpack.packb(wire)), name)
            assert got == v and type(got) is type(v), (name, v)
        for v in outside:
            wire = list(GOOD)
            wire[2 + i] = v
            with pytest.raises(DecodeError) as err:
                ControlSample.decode(msgpack.packb(wire))
            assert err.value.reason == "out_of_range", (name, v)
        wire = list(GOOD)
        wire[2 + i] = True
        with pytest.raises(DecodeError) as err:
            ControlSample.decode(msgpack.packb(wire))
        assert err.value.reason == "bad_type", name
        if not is_int and lo <= 0 <= hi:
            wire[2 + i] = 0
            got = getattr(ControlSample.decode(msgpack.packb(wire)), name)
            assert got == 0.0 and type(got) is float, name


def test_a_version_1_peer_is_refused_with_a_clear_reason() -> None:
    """Schema 1 had 9 fields and no energies: refused as a whole, saying what to do."""
    old = msgpack.packb(["cs", 1, 5, 1.0, 0.1, 0.0, 0.0, -1, 0.0])
    with pytest.raises(DecodeError) as err:
        ControlSample.decode(old)
    assert err.value.reason == "wrong_version"
    assert "version 1" in str(err.value) and f"this station {SCHEMA_VERSION}" in str(err.value)
    assert "same release on both stations" in str(err.value)


@pytest.mark.parametrize(
    "payload,reason",
    [
        (b"", "undecodable"),
        (b"\xc1", "undecodable"),
        (msgpack.packb(GOOD[:8]), "bad_length"),
        (msgpack.packb({"t": "cs"}), "bad_type"),
        (msgpack.packb(GOOD) + b"\x00" * 600, "oversized"),
    ],
)
def test_control_sample_malformed(payload: bytes, reason: str) -> None:
    with pytest.raises(DecodeError) as err:
        ControlSample.decode(payload)
    assert err.value.reason == reason


@settings(max_examples=300)
@given(st.binary(max_size=400))
def test_every_decoder_survives_garbage(data: bytes) -> None:
    for message in MESSAGES.values():
        try:
            message.decode(data)
        except DecodeError:
            pass  # the only way a decoder may refuse


def test_telemetry_round_trip_and_channel_checks() -> None:
    chans = {"t_s": np.arange(4, dtype=np.float32), "theta_rad": np.array([0, 0.1, np.nan, 0.3], dtype=np.float32)}
    tm = Telemetry("slave", 3, chans, {"scenario": "manual"})
    back = Telemetry.decode(tm.encode())
    assert back.side == "slave" and back.seq == 3 and back.status == {"scenario": "manual"}
    np.testing.assert_array_equal(back.channels["theta_rad"], chans["theta_rad"])  # NaN = not applicable
    raw = msgpack.unpackb(tm.encode(), raw=False)
    raw["ch"]["theta_rad"] = raw["ch"]["theta_rad"][:6]  # not a multiple of 4 bytes
    with pytest.raises(DecodeError, match="bad_field"):
        Telemetry.decode(msgpack.packb(raw))
    raw["ch"]["theta_rad"] = np.zeros(3, dtype="<f4").tobytes()  # a different length
    with pytest.raises(DecodeError, match="bad_length"):
        Telemetry.decode(msgpack.packb(raw))


def test_request_and_reply_round_trip_and_rejections() -> None:
    req = Request("gains.set", {"values": {"lambda": 7.0}})
    assert Request.decode(req.encode()) == req
    rep = Reply(True, data={"x": float("nan"), "y": (1, 2)})
    back = Reply.decode(rep.encode())
    assert back.ok and back.data == {"x": None, "y": [1, 2]}  # NaN travels as nil
    v = SCHEMA_VERSION
    for obj, reason in (
        ({"t": "rq", "v": v, "op": "reboot"}, "unknown_op"),
        ({"t": "rq", "v": v, "op": "status", "args": [1]}, "bad_field"),
        ({"t": "rq", "v": v, "op": "status", "args": {"a": float("inf")}}, "non_finite"),
        ({"t": "rq", "v": v, "op": "status", "args": {"a": {"b": {"c": {"d": {"e": {}}}}}}}, "bad_field"),
        ({"t": "rq", "v": v + 1, "op": "status"}, "wrong_version"),
    ):
        with pytest.raises(DecodeError) as err:
            Request.decode(msgpack.packb(obj))
        assert err.value.reason == reason, obj


def test_keys() -> None:
    assert keys.outbound("lab1", "master") == "teleop/lab1/m2s" == keys.inbound("lab1", "slave")
    assert keys.telemetry("lab1") == "teleop/lab1/telemetry/*"
    assert keys.control("lab1", "slave") == "teleop/lab1/ctl/slave"
    assert keys.side_of("teleop/lab1/alive/master") == "master"
    for bad in ("", "a/b", "a*", "x" * 65, "lab 1"):
        with pytest.raises(ValueError):
            keys.check_rig(bad)
    with pytest.raises(ValueError):
        keys.control("lab1", "observer")


def test_gain_assignments() -> None:
    assert parse_assignments(["lambda=8", " rho1 = 10"]) == {"lambda": 8.0, "rho1": 10.0}
    for item, message in (
        ("lambda", "needs a value"),
        ("lamda=8", "not a run-time gain"),
        ("lambda=fast", "is not a number"),
    ):
        with pytest.raises(ValueError, match=message):
            parse_assignments([item])
    assert "lambda" in GAINS and "afob.delta" in GAINS


class FakeClock:
    """Simulated time; ``sleep_until`` jumps there, ``work`` spends time like a tick's compute."""

    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t

    def sleep_until(self, t_s: float) -> None:
        self.t = max(self.t, t_s)


def test_loop_timer_paces_absolute_deadlines_and_skips_after_an_overrun() -> None:
    clock = FakeClock()
    timer = LoopTimer(clock, 0.005)  # type: ignore[arg-type]
    starts = []
    for k in range(10):
        starts.append(timer.wait())
        clock.t += 0.001 if k != 4 else 0.0123  # tick 4 overruns by more than two periods
        timer.done()
    periods = np.diff(starts)
    # absolute deadlines: every start on the 5 ms grid; after the overrun the schedule skips ahead
    # to the next deadline still in the future (no burst of catch-up ticks)
    assert np.allclose(periods[:4], 0.005) and np.allclose(periods[5:], 0.005)
    assert periods[4] == pytest.approx(0.015)
    assert timer.stats.ticks == 10 and timer.stats.misses == 2  # the overrunning tick and one skipped
    assert timer.last_compute_s == pytest.approx(0.001)


def test_the_deadline_spin_is_learnt_from_this_machines_wake_ups_within_its_bounds() -> None:
    """The real clock spins, after its sleep, as long as the 99th percentile of its last 256
    wake-ups' lateness plus a margin, never more than the fixed 0.2 ms it used to spin (so no more
    CPU than before) nor less than its floor; a clock given a spin keeps it. (A rule, not a timing:
    the figures it gives are in `teleop bench loop`.)"""
    clock = MonotonicClock()
    assert clock.learning and clock.spin_s == clock.SPIN_MAX_S
    for k in range(256):  # lateness 0..255 us; updated every 64 wake-ups once 128 are known
        clock._learn(k * 1e-6)
        if k == 126:
            assert clock.spin_s == clock.SPIN_MAX_S  # too few yet
    assert clock.spin_s == clock.SPIN_MAX_S  # the 99th percentile, 252 us, and the margin: above the cap
    for _ in range(256):  # a quiet machine: the floor
        clock._learn(0.0)
    assert clock.spin_s == clock.SPIN_MIN_S
    for _ in range(64):  # a few late wake-ups among quiet ones: the 99th percentile follows them
        clock._learn(90e-6)
    assert clock.spin_s == pytest.approx(90e-6 + clock.SPIN_MARGIN_S)
    t = clock.now()  # and on real sleeps every deadline is met or passed, never returned early
    for _ in range(100):
        t += 1e-3
        clock.sleep_until(t)
        assert clock.now() >= t
    assert clock.SPIN_MIN_S <= clock.spin_s <= clock.SPIN_MAX_S
    fixed = MonotonicClock(spin_s=5e-4)
    t = fixed.now()
    for _ in range(130):
        t += 1e-3
        fixed.sleep_until(t)
    assert fixed.spin_s == 5e-4 and not fixed.overshoot_s


@pytest.mark.parametrize("rate_hz, cap_us", [(200.0, 200.0), (1000.0, 50.0), (4000.0, 12.5)])
def test_a_learnt_spin_takes_at_most_a_twentieth_of_the_loops_period(rate_hz: float, cap_us: float) -> None:
    """A spin burns its core while it lasts: at 1 kHz the 0.2 ms a busy station's wake-ups asked
    for was a fifth of a core (the station's CPU 55 % -> 36 % with 50 us, the same period error's
    median; `teleop bench loop`). The timer bounds a learnt spin to 5 % of its period, below the
    floor too; a spin given explicitly (``--spin-us``) is the user's and is kept."""
    clock = MonotonicClock()
    timer = LoopTimer(clock, 1.0 / rate_hz)
    assert timer.clock.spin_cap_s == pytest.approx(cap_us * 1e-6)
    assert clock.spin_s == pytest.approx(cap_us * 1e-6)  # from the start, before anything is learnt
    for _ in range(256):  # wake-ups 0.3 ms late: the 99th percentile asks for more than the cap
        clock._learn(3e-4)
    assert clock.spin_s == pytest.approx(cap_us * 1e-6)
    for _ in range(256):  # a quiet machine: the floor, or the cap where that is lower
        clock._learn(0.0)
    assert clock.spin_s == pytest.approx(min(clock.SPIN_MIN_S, cap_us * 1e-6))
    given = MonotonicClock(spin_s=5e-4)
    LoopTimer(given, 1e-3)
    assert given.spin_s == 5e-4


def test_events_round_trip_and_a_hostile_event_is_refused() -> None:
    from protocol.messages import EVENT_KINDS, Event

    ev = Event("slave", "link", 12.5, {"from": "ok", "to": "lost", "trips": 1})
    assert Event.decode(ev.encode()) == ev
    assert ev.as_dict() == {
        "side": "slave",
        "kind": "link",
        "t_s": 12.5,
        "detail": {"from": "ok", "to": "lost", "trips": 1},
    }
    assert set(EVENT_KINDS) >= {"scenario", "link", "door", "watchdog", "drops", "request"}
    good = msgpack.unpackb(ev.encode())
    for field, bad, reason in (
        ("side", "router", "bad_field"),
        ("kind", "<script>", "bad_field"),
        ("t_s", float("nan"), "non_finite"),
        ("t_s", "now", "bad_type"),
        ("detail", [1, 2], "bad_field"),
        ("v", 2, "wrong_version"),
        ("t", "rq", "wrong_tag"),
    ):
        with pytest.raises(DecodeError) as err:
            Event.decode(msgpack.packb({**good, field: bad}))
        assert err.value.reason == reason, (field, bad)
    with pytest.raises(DecodeError, match="oversized"):
        Event.decode(msgpack.packb({**good, "detail": {"x": "y" * 70_000}}))


def test_the_status_on_the_wire_is_every_key_with_its_value_as_asdict_gives_it() -> None:
    """`StationStatus.to_wire` is a shallow copy (the station's loop builds one at 10 Hz; asdict cost
    14 times as much): the same dict as `dataclasses.asdict`, nested values included, every key."""
    import dataclasses

    from protocol.status import KEYS, StationStatus

    values = {k: float(i) for i, k in enumerate(KEYS)}
    values.update(energy={"e_in_j": 1.0, "w_j": -0.5}, sample_drops={"stale": 3}, recording=None, link="ok")
    st = StationStatus(**values)
    wire = st.to_wire()
    assert wire == dataclasses.asdict(st) and tuple(wire) == KEYS
    assert StationStatus.offline() == {**dataclasses.asdict(StationStatus()), "link": "lost"}
