"""Probe frames: non-finite values are bad frames at the parser; hostile bytes never raise."""

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.framing import (
    BINARY_PAYLOAD,
    SYNC,
    StreamParser,
    ascii_frame,
    binary_frame,
    crc16_ccitt_false,
    data_line,
)

GOOD = (100.0, -200.0, 45000.0, 0.1, 0.2, 9.8, 25.0)


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "NaN", "1e400", "-1e999"])
def test_an_ascii_frame_with_a_non_finite_value_is_counted_not_passed_on(bad):
    # Before: parsed as nan/inf; the store then refused the whole batch as "corrupted".
    body = "MAG,7,700," + ",".join(["1.5"] * 3 + [bad] + ["2.5"] * 3)
    p = StreamParser()
    res = p.feed(data_line(6, 600, GOOD) + ascii_frame(body) + data_line(8, 800, GOOD))
    assert [d.seq for d in res.data] == [6, 8]
    assert res.bad_values == 1 and res.checksum_errors == 0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_binary_frame_with_a_non_finite_value_is_counted_not_passed_on(bad):
    p = StreamParser(binary=True)
    frames = binary_frame(1, 10, GOOD) + binary_frame(2, 20, (*GOOD[:6], bad))
    res = p.feed(frames + binary_frame(3, 30, GOOD))
    assert [d.seq for d in res.data] == [1, 3]
    assert res.bad_values == 1 and res.checksum_errors == 0


def _valid_binary(seq, t_ms, raw_values):
    payload = BINARY_PAYLOAD.pack(seq, t_ms, *raw_values)
    body = bytes([len(payload)]) + payload
    return SYNC + body + struct.pack("<H", crc16_ccitt_false(body))


finite32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=2000)
@given(st.lists(st.binary(max_size=80) | st.sampled_from([b"$", b"\r\n", b"*", SYNC]),
                max_size=30),
       st.booleans())
def test_any_bytes_parse_without_raising_and_yield_only_finite_values(chunks, binary):
    p = StreamParser(binary=binary)
    for c in chunks:
        res = p.feed(c)
        for d in res.data:
            assert len(d.values) == 7 and all(math.isfinite(v) for v in d.values)
        assert res.garbage_bytes >= 0 and res.checksum_errors >= 0


@settings(max_examples=200, deadline=2000)
@given(st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1),
       st.lists(finite32, min_size=7, max_size=7), st.integers(1, 40))
def test_a_binary_frame_round_trips_exactly_whatever_the_chunking(seq, t_ms, values, cut):
    frame = _valid_binary(seq, t_ms, values)
    p = StreamParser(binary=True)
    got = [*p.feed(frame[:cut]).data, *p.feed(frame[cut:]).data]
    assert len(got) == 1
    assert (got[0].seq, got[0].t_ms) == (seq, t_ms)
    assert got[0].values == tuple(struct.unpack("<7f", struct.pack("<7f", *values)))


@settings(max_examples=200, deadline=2000)
@given(st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1),
       st.lists(st.floats(-1e7, 1e7), min_size=7, max_size=7))
def test_an_ascii_data_line_round_trips_to_its_printed_precision(seq, t_ms, values):
    res = StreamParser().feed(data_line(seq, t_ms, values))
    (d,) = res.data
    assert (d.seq, d.t_ms) == (seq, t_ms)
    for got, want in zip(d.values, values, strict=True):
        assert got == pytest.approx(want, rel=1e-5, abs=0.06)
