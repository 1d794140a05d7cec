"""The live plot's ring buffer and min/max decimation, and the widget drawing them."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from app.gui.live_plot import LivePlot
from app.gui.ring_buffer import ReadingRing, peak_decimate


def _readings(n: int, t0: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = t0 + np.arange(n) * 0.001
    k = np.arange(n, dtype=float)
    mag = np.c_[k, -k, 2 * k + 1]
    acc = np.c_[k / 10, np.ones(n), np.zeros(n)]
    return t, mag, acc


@settings(max_examples=60, deadline=None)
@given(capacity=st.integers(2, 50), chunks=st.lists(st.integers(0, 120), max_size=12))
def test_ring_keeps_exactly_the_newest_readings(capacity: int, chunks: list[int]) -> None:
    ring = ReadingRing(capacity)
    kept_t: list[float] = []
    kept_mx: list[float] = []
    start = 0
    for n in chunks:
        t, mag, acc = _readings(n, start * 0.001)
        mag[:, 0] += start
        ring.extend(t, mag, acc)
        kept_t += list(t)
        kept_mx += list(mag[:, 0])
        start += n
    t_all, v_all = ring.all()
    expect = kept_t[-capacity:] if kept_t else []
    assert len(ring) == len(expect)
    assert ring.total == sum(chunks)
    np.testing.assert_allclose(t_all, expect)
    np.testing.assert_allclose(v_all[0], np.float32(kept_mx[-capacity:] if kept_mx else []))


def test_ring_computes_field_and_gravity_magnitudes() -> None:
    ring = ReadingRing(10)
    ring.extend([0.0], [[30000.0, 0.0, 40000.0]], [[0.0, 6.0, 8.0]])
    _, v = ring.all()
    assert v[3, 0] == 50000.0
    assert v[7, 0] == 10.0


def test_window_holds_only_the_last_seconds() -> None:
    ring = ReadingRing(100_000)
    t, mag, acc = _readings(10_000)  # 10 s at 1000/s
    ring.extend(t, mag, acc)
    tw, vw = ring.window(2.0)
    assert tw[0] >= t[-1] - 2.0 and tw[-1] == t[-1]
    assert len(tw) == 2001  # 2 s inclusive at 1 ms spacing
    assert vw.shape == (8, 2001)


@settings(max_examples=80, deadline=None)
@given(
    values=st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=2000),
    bins=st.integers(1, 300),
)
def test_decimation_keeps_every_extreme(values: list[float], bins: int) -> None:
    y = np.array(values)
    t = np.arange(y.size, dtype=float)
    td, yd = peak_decimate(t, y[None, :], bins)
    assert yd.shape[1] == td.shape[0]
    assert yd.shape[1] <= max(2 * bins + 2, y.size)
    assert yd.max() == y.max() and yd.min() == y.min()
    assert np.all(np.diff(td) >= 0)  # still a function of time
    # every point drawn is a real reading's value, and each run's extremes are drawn
    assert set(yd[0]).issubset(set(y))
    if y.size > 2 * bins:
        per = -(-y.size // bins)
        for i in range(0, y.size, per):
            run = y[i : i + per]
            j = 2 * (i // per)
            assert yd[0, j] == run.min() and yd[0, j + 1] == run.max()


def test_single_spike_survives_ten_minutes_of_history(qtbot) -> None:  # type: ignore[no-untyped-def]
    plot = LivePlot(window_s=600.0)
    qtbot.addWidget(plot)
    plot.resize(800, 500)
    plot.show()
    n = 600_000
    t = np.arange(n) / 1000.0
    mag = np.tile([20000.0, 0.0, 45000.0], (n, 1))
    acc = np.tile([0.0, 0.0, 9.80665], (n, 1))
    mag[345_678, 1] = 900.0  # one reading out of 600 000
    plot.push(t, mag, acc)
    assert plot.drain() == n
    plot.redraw()
    x, y = plot.curves[1].getData()  # my
    assert len(x) <= 2 * 800  # about two points per pixel column, not 600 000
    assert y.max() == 900.0
    assert abs(x[np.argmax(y)] - 345.678) < 600.0 / 100  # drawn where it happened (~1 px)
    x_t, y_t = plot.curves[3].getData()  # |T|
    assert abs(y_t.min() - np.hypot(20000.0, 45000.0)) < 0.01


def test_push_from_samples_and_rolling_window(qtbot) -> None:  # type: ignore[no-untyped-def]
    from types import SimpleNamespace

    plot = LivePlot(window_s=5.0)
    qtbot.addWidget(plot)
    plot.show()
    samples = [
        SimpleNamespace(host_time=100.0 + i * 0.01, mag=(i, 0.0, 0.0), acc=(0.0, 0.0, 9.8))
        for i in range(2000)
    ]
    plot.push_samples(samples)
    qtbot.waitUntil(lambda: len(plot.ring) == 2000, timeout=2000)  # the widget's own timer
    plot.redraw()
    x, y = plot.curves[0].getData()
    assert x.min() >= 20.0 - 5.0 - 1e-9  # only the last 5 s of the 20 s pushed
    assert y.max() == 1999.0
    lo, hi = plot.mag_plot.getPlotItem().getViewBox().viewRange()[0]
    assert lo <= 14.99 + 1e-6 and 19.99 <= hi <= 19.99 + 0.5 + 1e-6  # newest in view, steps of w/10
    assert abs((hi - lo) - 5.5) < 1e-6
    ylo, yhi = plot.mag_plot.getPlotItem().getViewBox().viewRange()[1]
    assert ylo <= -1999.0 and yhi >= 1999.0  # symmetric range holds every component
    # a reading beyond the view moves the axis by a step, not the whole window
    plot.push([220.5], [[5.0, 0.0, 0.0]], [[0.0, 0.0, 9.8]])  # 120.5 s after the first
    plot.drain()
    plot.redraw()
    lo2, hi2 = plot.mag_plot.getPlotItem().getViewBox().viewRange()[0]
    assert lo2 <= 120.5 - 5.0 and hi2 >= 120.5
