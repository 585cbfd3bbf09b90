"""The dashboard's pure data side: ring buffers on the dashboard's clock, running metrics, decimation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bilateral import metrics
from protocol.messages import Telemetry
from web_ui.buffers import MAX_POINTS, RunningMetrics, SideBuffer, decimate


def batch(t0: float, n: int, seq: int) -> Telemetry:
    t = t0 + 0.005 * np.arange(n)
    return Telemetry("master", seq, {"t_s": t.astype(np.float32), "theta_rad": np.sin(t).astype(np.float32)}, {})


def test_side_buffer_maps_station_time_with_the_smallest_arrival_offset_and_wraps() -> None:
    buf = SideBuffer(seconds=1.0, max_rate_hz=100.0)  # 100 rows
    buf.add(batch(0.0, 10, 0), arrival=1000.050)  # 5 ms late...
    buf.add(batch(0.05, 10, 1), arrival=1000.100)  # ...and now only 5.5 ms: the smaller offset wins
    t, data = buf.window(-math.inf)
    assert t.size == 20 and data["theta_rad"].size == 20
    # the newest batch is mapped with offset 1000.100 - 0.095 = 1000.005
    assert t[-1] == pytest.approx(1000.100, abs=1e-6)
    for k in range(2, 12):  # 120 more rows: the ring keeps the newest 100, oldest first
        buf.add(batch(0.05 * k, 10, k), arrival=1000.005 + 0.05 * k + 0.045)
    t, data = buf.window(-math.inf)
    assert t.size == 100 and np.all(np.diff(t) > 0)
    assert buf.window(t[-1] - 0.0249)[0].size == 5  # a window selects by time


def test_running_metrics_equal_the_library_metrics_over_the_whole_run() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(0, 10, 0.005)
    th_d, th_m, th_s = np.sin(t), np.sin(t - 0.01), np.sin(t - 0.02) + rng.normal(0, 1e-3, t.size)
    run = RunningMetrics()
    for a in range(0, t.size, 37):  # windows overlap: only samples newer than seen are added
        b = min(t.size, a + 90)
        run.update(t[a:b], th_d[a:b], th_m[a:b], th_s[a:b])
    want = metrics.tracking(th_d, th_m, th_s)
    got = run.errors.value()
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=1e-9), key
    assert "| θm − θs |" in run.table()
    run.reset("contact-soft")
    assert run.table() == "_no data yet_"


def test_decimate_keeps_at_most_max_points() -> None:
    for n in (0, 1, MAX_POINTS, MAX_POINTS + 1, 24_000):
        k = decimate(n)
        assert len(range(0, n, k)) <= MAX_POINTS
    assert decimate(100) == 1


def test_a_first_batch_missing_channels_blinds_nothing_and_a_bad_batch_is_refused() -> None:
    buf = SideBuffer(seconds=1.0, max_rate_hz=100.0)
    t = np.arange(5, dtype=np.float32) * 0.005
    assert buf.add(Telemetry("slave", 0, {"t_s": t}, {}), arrival=10.0)  # only the clock
    full = {"t_s": t + 0.025, "theta_rad": np.full(5, 0.1, dtype=np.float32)}
    assert buf.add(Telemetry("slave", 1, full, {}), arrival=10.03)
    _, data = buf.window(-math.inf)
    assert np.isnan(data["theta_rad"][:5]).all() and np.allclose(data["theta_rad"][5:], 0.1)
    assert "tau_ext_nm" in data  # every record field exists (NaN until sent)
    assert not buf.add(Telemetry("slave", 2, {"theta_rad": np.zeros(3, dtype=np.float32)}, {}), arrival=10.1)
    bad_t = np.array([0.1, np.nan, 0.2], dtype=np.float32)
    assert not buf.add(Telemetry("slave", 3, {"t_s": bad_t}, {}), arrival=10.1)
    assert buf.n == 10  # the refused batches stored nothing


def test_gain_fields_from_the_wire_are_validated() -> None:
    from protocol.gains import FieldSpec

    good = {
        "name": "lambda",
        "group": "controller.fntsmc",
        "value": 8.0,
        "default": 8.0,
        "lo": 0.0,
        "hi": None,
        "lo_open": True,
        "hi_open": False,
        "unit": "1/s",
        "doc": "surface gain",
    }
    assert FieldSpec.from_wire(good).hi == math.inf
    for bad, message in (
        ({k: v for k, v in good.items() if k != "group"}, "without 'group'"),
        ({**good, "value": "8"}, "not a finite number"),
        ({**good, "value": float("nan")}, "finite"),
        ({**good, "name": "rm -rf"}, "not a run-time gain"),
        (["lambda"], "not a map"),
    ):
        with pytest.raises(ValueError, match=message):
            FieldSpec.from_wire(bad)


def test_plot_data_carries_no_nan() -> None:
    """uPlot takes NaN as a number (an all-NaN series blanks the plot): none is ever sent."""
    from web_ui.buffers import plottable

    nan = np.nan
    theta_d = np.array([0.0, 1.0, 2.0, 3.0])
    intent = np.full(4, nan)  # free space: no hand
    rtt = np.array([nan, nan, 4.0, 5.0])  # before the first echo
    theta_m = np.array([0.5, 1.5, 2.5, 3.5])
    was = np.array([1.0, 2.0, nan, nan])  # applied earlier, not now
    out = plottable((theta_d, intent, rtt, theta_m, was))
    assert all(np.isfinite(y).all() for y in out)
    np.testing.assert_array_equal(out[0], theta_d)
    np.testing.assert_array_equal(out[2], [4.0, 4.0, 4.0, 5.0])  # nearest value held
    # not applicable now: an exact copy of the last series that applies, drawn after it (covered)
    np.testing.assert_array_equal(out[1], theta_m)
    np.testing.assert_array_equal(out[4], theta_d)  # nothing after it applies: the first that does
    assert np.array_equal(plottable((np.full(3, nan),))[0], np.zeros(3))
