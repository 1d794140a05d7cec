"""procedures.reference_align: a reference's stored frames put beside the probe's readings."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from procedures.errors import ProceduresInputError
from procedures.reference_align import CLOCK_FROM_FRAMES, CLOCK_FROM_STATUS, align
from procedures.reference_setup import ReferenceSetup
from procedures.store.rows import ReferenceRow, ReferenceStatusRow

HOST0 = 1.8e9  # host clock around 2027
SITE_NED = np.array([19_000.0, 1_200.0, 45_000.0])


def frames_of(stamps_s, ned, offset_s, setup, latency_s=None):
    """Frames as the recorder stores them: the reference's clock, its own axes, the
    host's arrival time = stamp + offset + latency."""
    stamps_s = np.asarray(stamps_s, float)
    lat = np.full(stamps_s.size, 0.004) if latency_s is None else latency_s
    own = np.asarray(ned, float) @ setup.to_ned()  # NED -> its axes (orthonormal)
    return [ReferenceRow(float(s + offset_s + lt), k, int(round(s * 1000)),
                         (float(v[0]), float(v[1]), float(v[2])), 21.0)
            for k, (s, v, lt) in enumerate(zip(stamps_s, own, lat, strict=True))]


def test_linear_variation_is_interpolated_on_the_host_clock_in_ned():
    setup = ReferenceSetup("refmag", axes=("east", "north", "up"))
    offset = 3.7
    stamps = HOST0 - offset + np.arange(0.0, 120.0, 1.0)  # 1 Hz, reference clock
    slope = np.array([0.5, -0.2, 0.1])  # nT/s, NED
    ned = SITE_NED + (stamps + offset - HOST0)[:, None] * slope
    rng = np.random.default_rng(1)
    lat = 0.002 + 0.01 * rng.random(stamps.size)
    lat[0] = 0.002
    frames = frames_of(stamps, ned, offset, setup, lat)
    t = HOST0 + rng.uniform(5.0, 115.0, 40)
    al = align(t, frames, [], setup)
    assert al.clock_source == CLOCK_FROM_FRAMES
    assert al.clock.offset_s == pytest.approx(offset + 0.002, abs=1e-6)
    assert np.all(al.covered)
    # variation = field - its median over the run; the lower-envelope offset leaves
    # 2 ms of latency, 0.001 nT at these rates
    truth = (t - HOST0)[:, None] * slope
    got = al.variation_nt
    d = (got - got.mean(axis=0)) - (truth - truth.mean(axis=0))
    assert np.abs(d).max() < 0.01
    c = al.conditions
    # over the frames the readings span (to the frame before the first, after the last)
    assert c.range_ned_nt[0] == pytest.approx(0.5 * (t.max() - t.min()), abs=1.0)
    assert c.range_ned_nt[1] == pytest.approx(0.2 * (t.max() - t.min()), abs=0.4)
    assert c.max_rate_nt_per_s == pytest.approx(float(np.linalg.norm(slope)), rel=1e-3)
    assert c.n_disturbed == 0 and not np.any(al.disturbed)


def test_the_status_rows_offset_is_used_when_stored():
    setup = ReferenceSetup("refmag")
    stamps = HOST0 + np.arange(0.0, 30.0, 0.5)
    frames = frames_of(stamps, np.tile(SITE_NED, (stamps.size, 1)), -4.0, setup)
    status = [ReferenceStatusRow(HOST0, None, None, 0, 0, 0, 0, 0, 0, 0),
              ReferenceStatusRow(HOST0 + 10, -4.001, 0.003, 50, 0, 0, 0, 0, 0, 0)]
    al = align(HOST0 - 4.0 + np.array([3.0, 7.25]), frames, status, setup)
    assert al.clock_source == CLOCK_FROM_STATUS
    assert al.clock.offset_s == pytest.approx(-4.001)
    np.testing.assert_allclose(al.variation_nt, 0.0, atol=1e-9)


def test_gaps_and_readings_outside_the_record_are_not_covered():
    setup = ReferenceSetup("refmag")
    stamps = np.concatenate([np.arange(0.0, 50.0), np.arange(60.0, 100.0)]) + HOST0
    frames = frames_of(stamps, np.tile(SITE_NED, (stamps.size, 1)), 0.0, setup)
    t = HOST0 + np.array([-1.0, 10.0, 49.0, 55.0, 59.5, 60.0, 99.0, 101.0])
    al = align(t + 0.004, frames, [], setup)
    assert al.covered.tolist() == [False, True, True, False, False, True, True, False]
    assert np.all(np.isnan(al.variation_nt[~al.covered]))
    assert np.all(np.isfinite(al.variation_nt[al.covered]))
    assert al.conditions.n_uncovered == 4
    assert not np.any(al.disturbed[~al.covered])


def test_a_step_flags_the_readings_beside_it_as_one_span():
    setup = ReferenceSetup("refmag", rate_limit_nt_per_s=2.0)
    stamps = HOST0 + np.arange(0.0, 60.0)
    ned = np.tile(SITE_NED, (stamps.size, 1))
    ned[30:, 1] += 30.0  # a 30 nT step east between frames 29 and 30
    frames = frames_of(stamps, ned, 0.0, setup, np.zeros(stamps.size))
    t = HOST0 + np.arange(0.25, 59.0, 0.5)
    al = align(t, frames, [], setup)
    # at 1 Hz the rate is the slope over the two frames on each side of the reading: the
    # readings whose four frames hold the step, one frame period either side of it; the
    # largest, 30 nT mid-way through four frames 1 s apart, is 12 nT/s
    flagged = t[al.disturbed] - HOST0
    assert flagged.min() > 28.0 and flagged.max() < 31.0 and flagged.size == 6
    (span,) = al.conditions.disturbed
    assert span.n_readings == 6 and span.max_rate_nt_per_s == pytest.approx(12.0)
    assert al.conditions.range_ned_nt[1] == pytest.approx(30.0)
    assert al.conditions.max_rate_nt_per_s == pytest.approx(12.0)


def test_too_few_frames_is_one_line():
    setup = ReferenceSetup("refmag")
    frames = frames_of([HOST0], [SITE_NED], 0.0, setup)
    with pytest.raises(ProceduresInputError, match="two or more"):
        align([HOST0], frames, [], setup)


@settings(max_examples=60, deadline=None)
@given(offset=st.floats(-5.0, 5.0), rate=st.floats(0.2, 20.0),
       axes=st.sampled_from([("north", "east", "down"), ("south", "west", "down"),
                             ("east", "down", "north"), ("up", "north", "west")]),
       seed=st.integers(0, 2**31))
def test_interpolation_stays_between_the_frames_around_it(offset, rate, axes, seed):
    rng = np.random.default_rng(seed)
    setup = ReferenceSetup("refmag", axes=axes)
    stamps = HOST0 - offset + np.cumsum(rng.uniform(0.5, 1.5, 40)) / rate
    stamps = np.round(stamps * 1000.0) / 1000.0  # the reference stamps whole ms
    ned = SITE_NED + rng.normal(0.0, 5.0, (stamps.size, 3)).cumsum(axis=0)
    frames = frames_of(stamps, ned, offset, setup, np.zeros(stamps.size))
    host = stamps + offset
    t = rng.uniform(host[0], host[-1], 25)
    al = align(t, frames, [], setup)
    assert al.clock.offset_s == pytest.approx(offset, abs=1e-3)
    v = al.variation_nt + np.asarray(al.origin_ned_nt)
    for k in np.flatnonzero(al.covered):
        j = min(int(np.searchsorted(host, t[k], side="right")) - 1, host.size - 2)
        lo = np.minimum(ned[j], ned[j + 1]) - 0.05
        hi = np.maximum(ned[j], ned[j + 1]) + 0.05
        assert np.all((lo <= v[k]) & (v[k] <= hi))
    assert math.isfinite(al.conditions.total_range_nt)


def test_the_variation_is_zero_at_the_first_reading_even_on_a_ramp():
    # the bench's field holds at the run's start: a constant left in the variation would
    # turn every azimuth (a median over the run gave 0.28 deg in a 200 nT storm)
    setup = ReferenceSetup("refmag")
    host = HOST0 + np.arange(-2.0, 200.0, 0.5)
    stamps = host - 1.5  # the reference's clock is 1.5 s behind the host's
    rng = np.random.default_rng(4)
    ned = SITE_NED + np.clip(host - HOST0, 0.0, None)[:, None] * np.array([0.5, -0.4, 0.1])
    ned = ned + rng.normal(0.0, 0.1, ned.shape)
    frames = frames_of(stamps, ned, 1.5, setup, np.zeros(stamps.size))
    t = HOST0 + np.arange(0.0, 190.0, 1.0)
    al = align(t, frames, [], setup)
    assert np.abs(al.variation_nt[0]).max() < 0.5
    assert al.variation_nt[-1] == pytest.approx([0.5 * 189, -0.4 * 189, 0.1 * 189], abs=0.5)


@pytest.mark.parametrize("hz", [10, 50])
def test_sensor_noise_alone_flags_no_reading(hz):
    """A quiet field with the sensor's 0.05 nT of noise: no reading is disturbed and the
    largest rate stays far below the limit, as the live display shows it (the rate
    between consecutive frames alone reaches 2.9 nT/s at 10 Hz and 15 nT/s at 50 Hz)."""
    setup = ReferenceSetup("refmag", rate_limit_nt_per_s=2.0)
    rng = np.random.default_rng(7)
    stamps = HOST0 + np.arange(0.0, 600.0, 1.0 / hz)
    ned = SITE_NED + rng.normal(0.0, 0.05, (stamps.size, 3))
    frames = frames_of(stamps, ned, 0.0, setup, np.zeros(stamps.size))
    t = HOST0 + np.arange(1.5, 599.0, 1.0)
    al = align(t, frames, [], setup)
    assert not np.any(al.disturbed) and al.conditions.disturbed == ()
    assert al.conditions.max_rate_nt_per_s < 0.5


def test_the_certificate_rate_is_the_live_estimator_centred():
    """The rate at each reading is the live display's estimator (a slope over a second of
    frames) centred on the reading, and on a smooth ramp both read alike."""
    from calibration.disturbance import trailing_rates, windowed_rates

    setup = ReferenceSetup("refmag", rate_limit_nt_per_s=2.0)
    stamps = HOST0 + np.arange(0.0, 60.0, 0.1)
    ned = np.tile(SITE_NED, (stamps.size, 1))
    ned[:, 0] += 0.5 * np.maximum(stamps - HOST0 - 20.0, 0.0) ** 1.5  # a growing ramp
    frames = frames_of(stamps, ned, 0.0, setup, np.zeros(stamps.size))
    t = HOST0 + np.arange(2.05, 59.0, 0.5)
    al = align(t, frames, [], setup)
    centred = windowed_rates(t, stamps, ned, centred=True)
    assert al.rate_nt_per_s == pytest.approx(centred, rel=1e-9, abs=1e-9)
    assert list(al.disturbed) == list(centred > 2.0) and np.any(al.disturbed)
    # half a window later the live display showed the same rate, within the ramp's
    # change over that half second
    live = trailing_rates(t + 0.5, stamps, ned)
    assert live == pytest.approx(centred, rel=0.05, abs=0.05)
