"""Hostile bytes at the reference magnetometer driver, and the clock-offset estimator:
never an exception, never a hang, never a number outside its range handed on."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.clock_offset import estimate_clock_offset
from drivers.framing import ascii_frame
from drivers.profiles import load_refmag_profile, reference_profile
from drivers.refmag import MAX_UTC_MS, MIN_UTC_MS, Refmag, parse_ref_body

PROFILE = load_refmag_profile(reference_profile("refmag"))

number = st.one_of(st.floats(), st.integers(-10**30, 10**30), st.sampled_from(
    ["nan", "inf", "-0", "1e400", "", " 1", "1_000", "0x10", "\u0661", "²", "1e-400"]))
field = number.map(str)
hostile_body = st.lists(field, min_size=0, max_size=9).map(lambda xs: ",".join(["REF", *xs]))


def _check_sample(s) -> None:
    assert 0 <= s.seq < 2**32
    assert MIN_UTC_MS <= s.utc_ms <= MAX_UTC_MS
    assert all(math.isfinite(v) and abs(v) <= PROFILE.max_field_nt for v in s.field_nt)
    assert PROFILE.min_temp_c <= s.temp_c <= PROFILE.max_temp_c


@settings(max_examples=300, deadline=2000)
@given(st.lists(st.binary(max_size=80) | hostile_body.map(lambda b: ascii_frame(b.encode()))
                | st.sampled_from([b"$", b"\r\n", b"*", b"$REF,"]), max_size=30))
def test_any_bytes_never_raise_and_every_sample_is_in_range(chunks):
    ref = Refmag(PROFILE)            # not opened: its reader's parsing, fed directly
    for c in chunks:
        ref._handle(c, 0.0)
    st_ = ref.stats
    assert st_.frames == ref.samples.qsize()
    while not ref.samples.empty():
        _check_sample(ref.samples.get_nowait())


@settings(max_examples=300, deadline=2000)
@given(hostile_body)
def test_a_hostile_body_parses_in_range_or_is_named_bad(body):
    got = parse_ref_body(body, PROFILE)
    if isinstance(got, str):
        assert got in ("malformed", "out_of_range")
    else:
        seq, utc_ms, field_nt, temp = got
        assert 0 <= seq < 2**32 and MIN_UTC_MS <= utc_ms <= MAX_UTC_MS
        assert all(math.isfinite(v) and abs(v) <= PROFILE.max_field_nt for v in field_nt)
        assert PROFILE.min_temp_c <= temp <= PROFILE.max_temp_c


nt = st.floats(-PROFILE.max_field_nt, PROFILE.max_field_nt).map(lambda x: round(x, 2))


@settings(max_examples=200, deadline=2000)
@given(st.integers(0, 2**32 - 1), st.integers(MIN_UTC_MS, MAX_UTC_MS), nt, nt, nt,
       st.floats(-40, 85).map(lambda x: round(x, 2)))
def test_a_valid_frame_comes_through_unchanged(seq, utc_ms, bx, by, bz, temp):
    ref = Refmag(PROFILE)
    ref._handle(ascii_frame(f"REF,{seq},{utc_ms},{bx},{by},{bz},{temp}"), 1.5)
    s = ref.samples.get_nowait()
    assert (s.seq, s.utc_ms, s.field_nt, s.temp_c, s.host_time) == \
        (seq, utc_ms, (bx, by, bz), temp, 1.5)


@settings(max_examples=200, deadline=2000)
@given(st.floats(-5.0, 5.0), st.lists(st.floats(0.0, 0.5), min_size=1, max_size=200),
       st.floats(1.7e9, 1.8e9))
def test_the_offset_is_the_lower_envelope(offset, latencies, t0):
    latencies[len(latencies) // 2] = 0.0     # one frame came as fast as the line allows
    stamps = [t0 + 0.1 * i for i in range(len(latencies))]
    arrivals = [s + offset + lat for s, lat in zip(stamps, latencies, strict=True)]
    est = estimate_clock_offset(stamps, arrivals)
    assert est.offset_s == pytest.approx(offset, abs=1e-6)
    assert 0.0 <= est.median_latency_s <= 0.5 + 1e-6
    assert est.to_host(stamps[0]) == pytest.approx(stamps[0] + offset, abs=1e-6)


@pytest.mark.parametrize(("stamps", "arrivals", "message"), [
    ([], [], "no frames"), ([1.0], [1.0, 2.0], "1 stamps but 2"),
    ([math.nan], [1.0], "not finite")])
def test_the_estimator_refuses_what_it_cannot_use(stamps, arrivals, message):
    with pytest.raises(ValueError, match=message):
        estimate_clock_offset(stamps, arrivals)
