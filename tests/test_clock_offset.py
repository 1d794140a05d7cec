"""drivers.clock_offset in numpy against a straightforward reference written here, and the
recorder's running estimate against the whole-run one."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.clock_offset import ClockOffsetTracker, estimate_clock_offset


def reference_estimate(stamps: list[float], arrivals: list[float]) -> tuple[float, float]:
    """(offset, median latency above it): min and median of arrival - stamp, by a sort."""
    d = sorted(a - s for s, a in zip(stamps, arrivals, strict=True))
    mid = len(d) // 2
    median = d[mid] if len(d) % 2 else 0.5 * (d[mid - 1] + d[mid])
    return d[0], median - d[0]


frames = st.integers(1, 300).flatmap(lambda n: st.tuples(
    st.floats(1.7e9, 1.8e9),
    st.lists(st.floats(-5.0, 5.0), min_size=n, max_size=n),
    st.lists(st.floats(0.0, 0.5), min_size=n, max_size=n)))


def frames_of(t0: float, offsets: list[float], latencies: list[float]
              ) -> tuple[list[float], list[float]]:
    stamps = [t0 + 0.02 * i for i in range(len(offsets))]
    return stamps, [s + o + lat for s, o, lat in zip(stamps, offsets, latencies, strict=True)]


@settings(max_examples=300, deadline=None)
@given(frames)
def test_the_estimate_is_the_min_and_median_of_arrival_minus_stamp(case):
    stamps, arrivals = frames_of(*case)
    offset, median = reference_estimate(stamps, arrivals)
    est = estimate_clock_offset(stamps, arrivals)
    assert est.n == len(stamps)
    assert est.offset_s == pytest.approx(offset, abs=1e-9)
    assert est.median_latency_s == pytest.approx(median, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(frames, st.lists(st.integers(1, 40), min_size=1, max_size=20))
def test_the_running_estimate_over_batches_is_the_whole_runs(case, cuts):
    stamps, arrivals = frames_of(*case)
    tracker = ClockOffsetTracker()
    assert tracker.estimate() is None
    i = 0
    for c in [*cuts, len(stamps)]:   # batches of any size, the last takes the rest
        tracker.add(stamps[i:i + c], arrivals[i:i + c])
        i += c
        if i >= len(stamps):
            break
        got = tracker.estimate()
        assert got is not None
        offset, median = reference_estimate(stamps[:i], arrivals[:i])
        assert (got.n, got.offset_s) == (i, pytest.approx(offset, abs=1e-9))
        assert got.median_latency_s == pytest.approx(median, abs=1e-9)
    got = tracker.estimate()
    offset, median = reference_estimate(stamps, arrivals)
    assert got is not None and got.n == len(stamps)
    assert got.offset_s == pytest.approx(offset, abs=1e-9)
    assert got.median_latency_s == pytest.approx(median, abs=1e-9)


def test_numpy_arrays_are_taken_as_well_as_lists():
    stamps = np.arange(10.0) + 1.7e9
    est = estimate_clock_offset(stamps, stamps + 2.5 + np.linspace(0.0, 0.009, 10))
    assert est.offset_s == pytest.approx(2.5, abs=1e-6)
    assert est.median_latency_s == pytest.approx(0.0045, abs=1e-6)


@pytest.mark.parametrize(("stamps", "arrivals", "message"), [
    ([1.0], [math.inf], "not finite"), ([1.0, 2.0], [1.0], "2 stamps but 1")])
def test_the_tracker_refuses_what_the_estimator_refuses(stamps, arrivals, message):
    with pytest.raises(ValueError, match=message):
        ClockOffsetTracker().add(stamps, arrivals)
