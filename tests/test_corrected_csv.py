"""The CORRECTED.csv writer (calibration.readings_csv.format_corrected_csv): a pure function."""

import csv
import io

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.correct import Corrected
from calibration.readings import Readings
from calibration.readings_csv import format_corrected_csv


def case(seed, n, with_acc, with_temp, with_rows):
    rng = np.random.default_rng(seed)
    alpha = rng.choice([0.0, 90.0, 180.0], n)
    theta = rng.choice([30.0, 90.0], n)
    phi = np.full(n, 45.0)
    temp = rng.uniform(-40.0, 200.0, n) if with_temp else None
    rows = np.arange(n) + 7 if with_rows else None
    r = Readings.from_degrees(
        alpha,
        theta,
        phi,
        rng.normal(0, 3e4, (n, 3)),
        acc=rng.normal(0, 5, (n, 3)) if with_acc else None,
        temp_c=temp,
        row=rows,
    )
    c = Corrected(
        mag=rng.normal(0, 3e4, (n, 3)),
        acc=rng.normal(0, 5, (n, 3)) if with_acc else None,
        azimuth=rng.uniform(0, 2 * np.pi, n),
        zenith=rng.uniform(0, np.pi, n),
        toolface=rng.uniform(0, 2 * np.pi, n),
        temp_c=temp,
        out_of_range=rng.random(n) < 0.3,
        valid_c=(25.0, 150.0),
    )
    return r, c


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 20), st.booleans(), st.booleans(), st.booleans())
def test_every_row_keeps_its_identity_and_values(seed, n, with_acc, with_temp, with_rows):
    r, c = case(seed, n, with_acc, with_temp, with_rows)
    got = list(csv.DictReader(io.StringIO(format_corrected_csv(r, c))))
    assert len(got) == n
    assert ("ax_ms2" in got[0]) == with_acc
    lines = [int(x["line"]) for x in got]
    assert lines == (list(range(7, 7 + n)) if with_rows else list(range(n)))
    assert [int(x["attitude"]) for x in got] == list(r.attitude_id)
    np.testing.assert_allclose([float(x["alpha_deg"]) for x in got], np.degrees(r.alpha))
    # Full precision: the values parse back as written.
    np.testing.assert_array_equal(
        [[float(x[k]) for k in ("mx_nt", "my_nt", "mz_nt")] for x in got], c.mag
    )
    if with_acc:
        np.testing.assert_array_equal(
            [[float(x[k]) for k in ("ax_ms2", "ay_ms2", "az_ms2")] for x in got], c.acc
        )
    np.testing.assert_allclose([float(x["azimuth_deg"]) for x in got], c.azimuth_deg)
    np.testing.assert_allclose([float(x["toolface_deg"]) for x in got], c.toolface_deg)
    if with_temp:
        np.testing.assert_array_equal([float(x["temp_c"]) for x in got], c.temp_c)
    else:
        assert all(x["temp_c"] == "" for x in got)
    assert [x["out_of_range"] == "1" for x in got] == list(c.out_of_range)
    assert all(x["out_of_range"] in ("0", "1") for x in got)
