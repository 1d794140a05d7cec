"""Disturbance detection on constructed reference series."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.designs import standard_36
from calibration.disturbance import field_rates, flag_disturbed, verify_undisturbed
from calibration.errors import CalibrationInputError
from calibration.fit import fit
from calibration.reference import FieldReference
from calibration.synthetic import Noise, SyntheticProbe, random_truth
from calibration.verify import verify


def quiet_with_step(at_s: float, size_nt: float) -> tuple[np.ndarray, np.ndarray]:
    """1 Hz reference over 600 s: a 0.01 nT/s drift and a step in the second after at_s."""
    t = np.arange(0.0, 601.0)
    f = np.zeros((t.size, 3))
    f[:, 0] = 0.01 * t
    f[t > at_s, 2] += size_nt
    return t, f


def test_a_step_flags_the_readings_beside_it_with_its_rate():
    t, f = quiet_with_step(100.0, 30.0)
    readings_t = np.array([50.0, 100.2, 100.9, 101.5, 300.0])
    d = flag_disturbed(readings_t, t, f, limit_nt_s=1.0)
    assert d.flagged.tolist() == [False, True, True, False, False]
    assert abs(d.rate_nt_s[1] - 30.0) < 0.01
    assert abs(d.rate_nt_s[0] - 0.01) < 1e-9
    wide = flag_disturbed(readings_t, t, f, limit_nt_s=1.0, window_s=4.0)
    assert wide.flagged.tolist() == [False, True, True, True, False]
    assert d.n_flagged == 2


@settings(max_examples=60, deadline=None)
@given(
    st.floats(10.0, 580.0),
    st.floats(2.0, 200.0),
    st.floats(0.0, 20.0),
    st.lists(st.floats(0.0, 600.0), min_size=1, max_size=40),
)
def test_flags_are_the_readings_within_half_a_window_of_the_step(at, size, window, times):
    t, f = quiet_with_step(at, size)
    tr = np.array(times)
    d = flag_disturbed(tr, t, f, limit_nt_s=1.0, window_s=window)
    j = int(np.floor(at))  # the step is in the interval [j, j + 1]
    near = (tr + window / 2 >= j) & (tr - window / 2 <= j + 1)
    # Readings exactly on an interval's edge may belong to either side.
    edge = np.isclose(tr + window / 2, j) | np.isclose(tr - window / 2, j + 1)
    assert np.array_equal(d.flagged[~edge], near[~edge])
    assert np.all(d.rate_nt_s[d.flagged] >= size - 0.1)


def test_field_rates_is_the_vector_rate():
    t = np.array([0.0, 2.0, 3.0])
    f = np.array([[0.0, 0.0, 0.0], [6.0, 8.0, 0.0], [6.0, 8.0, 5.0]])
    np.testing.assert_allclose(field_rates(t, f), [5.0, 5.0])


def test_hostile_reference_series_are_one_line():
    t, f = quiet_with_step(100.0, 30.0)
    t[10] = t[9]
    with pytest.raises(CalibrationInputError, match="reference sample 10: .*strictly increasing"):
        flag_disturbed([5.0], t, f, 1.0)
    t, f = quiet_with_step(100.0, 30.0)
    with pytest.raises(CalibrationInputError, match="reading 1 at 700.0 s lies outside"):
        flag_disturbed([5.0, 700.0], t, f, 1.0)
    with pytest.raises(CalibrationInputError, match="limit_nt_s"):
        flag_disturbed([5.0], t, f, -1.0)
    with pytest.raises(CalibrationInputError, match="shape"):
        flag_disturbed([5.0], t, f[:, :2], 1.0)


def test_verification_without_the_flagged_readings():
    rng = np.random.default_rng(5)
    ref = FieldReference(50_000.0, 65.0)
    p = SyntheticProbe(random_truth(rng), Noise(10.0, 0.002), rng=rng, reference=ref)
    r = p.readings(standard_36(), 10)
    res = fit(r, ref)
    times = np.arange(len(r)) * 0.5
    t = np.arange(0.0, times[-1] + 2.0)
    f = np.zeros((t.size, 3))
    f[t > 40.0, 0] = 50.0  # a step within 40-41 s: the readings at 40.0 and 40.5 s
    d = flag_disturbed(times, t, f, limit_nt_s=5.0)
    assert d.n_flagged == 2
    v = verify_undisturbed(r, res, d)
    assert int(v.n_readings.sum()) == len(r) - 2
    whole = verify(r, res)
    assert int(whole.n_readings.sum()) == len(r)
    with pytest.raises(CalibrationInputError, match="nothing left to verify"):
        verify_undisturbed(r, res, flag_disturbed(times, t, f + t[:, None] * 100.0, 5.0))
