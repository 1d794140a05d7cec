import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.designs import heldout_36, standard_36
from calibration.errors import CalibrationInputError, NotIdentifiableError
from calibration.fit import fit
from calibration.reference import FieldReference
from calibration.synthetic import Noise, SyntheticProbe, random_truth
from calibration.verify import verify

TRUE = FieldReference(50_000.0, 65.0)


def probe_for(seed, noise=None, alpha0_deg=0.0, field=TRUE):
    noise = Noise(0.0, 0.0) if noise is None else noise
    rng = np.random.default_rng(seed)
    truth = random_truth(rng)
    return truth, SyntheticProbe(truth, noise, rng=rng, reference=field, alpha0_deg=alpha0_deg)


@settings(max_examples=30, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.floats(-180.0, 180.0),
    st.floats(15.0, 80.0),
    st.booleans(),
    st.floats(-3.0, 3.0),
)
def test_noiseless_truth_is_recovered_exactly(seed, alpha0_deg, dip_deg, south, dip_error_deg):
    # Northern and southern hemispheres; the equator is a case of its own (below).
    dip_deg = -dip_deg if south else dip_deg
    field = FieldReference(TRUE.total_nt, dip_deg)
    truth, probe = probe_for(seed, alpha0_deg=alpha0_deg, field=field)
    readings = probe.readings(standard_36(), 2)
    given_ref = FieldReference(TRUE.total_nt, dip_deg + dip_error_deg)
    res = fit(readings, given_ref, free=("dip", "alpha0"))
    np.testing.assert_allclose(res.magnetometer.params.K, truth.mag.matrix, atol=1e-9)
    np.testing.assert_allclose(res.magnetometer.offset, truth.mag.offset, atol=1e-6)
    assert res.accelerometer is not None
    np.testing.assert_allclose(res.accelerometer.matrix @ truth.acc.matrix, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(res.accelerometer.offset, truth.acc.offset, atol=1e-9)
    assert abs(np.degrees(res.dip) - dip_deg) < 1e-8
    assert abs((np.degrees(res.alpha0) - alpha0_deg + 180.0) % 360.0 - 180.0) < 1e-8
    assert res.bench["dip"].free and res.bench["alpha0"].free
    assert not res.bench["total_field"].free


def test_fixed_bench_quantities_are_used_and_reported_as_given():
    truth, probe = probe_for(
        1, Noise(10.0, 0.002), alpha0_deg=3.0, field=FieldReference(50_000, 66)
    )
    r = probe.readings(standard_36(), 20)
    res = fit(r, TRUE, free=(), alpha0_deg=3.0)
    assert not res.bench["dip"].free and res.bench["dip"].sigma == 0.0
    assert res.bench["dip"].value == pytest.approx(TRUE.dip)
    # A dip 1 deg off that is held fixed cannot fit the data: residuals far above the noise.
    assert res.magnetometer.residuals.sigma > 30.0
    freed = fit(r, TRUE, free="dip", alpha0_deg=3.0)
    assert freed.magnetometer.residuals.sigma == pytest.approx(10.0, rel=0.05)
    assert np.degrees(freed.dip) == pytest.approx(66.0, abs=0.01)


def test_residual_statistics_match_the_noise():
    _, probe = probe_for(2, Noise(25.0, 0.003), alpha0_deg=-5.0)
    res = fit(probe.readings(standard_36(), 20), TRUE)
    st_m = res.magnetometer.residuals
    assert st_m.n_readings == 720 and st_m.n_attitudes == 36
    assert st_m.dof == 3 * 720 - 14
    assert st_m.sigma == pytest.approx(25.0, rel=0.05)
    assert res.accelerometer is not None
    assert res.accelerometer.residuals.sigma == pytest.approx(0.003, rel=0.05)


def test_stated_uncertainties_match_the_scatter_of_repeated_fits():
    z = []
    for seed in range(40):
        truth, probe = probe_for(100 + seed, Noise(20.0, 0.002), alpha0_deg=seed - 20.0)
        res = fit(probe.readings(standard_36(), 10), TRUE)
        t = res.magnetometer
        z.append((t.params.vector() - truth.mag.params.vector()) / t.sigma)
        z[-1] = np.append(z[-1], (res.alpha0 - np.radians(seed - 20.0)) / res.bench["alpha0"].sigma)
    z = np.array(z)
    assert 0.85 < z.std() < 1.15
    assert 0.90 < np.mean(np.abs(z) <= 2) < 0.99


def test_magnetometer_only():
    truth, probe = probe_for(3, Noise(5.0, 0.0), alpha0_deg=2.0)
    r = probe.readings(standard_36(), 5)
    r = type(r)(r.alpha, r.theta, r.phi, r.mag, attitude_id=r.attitude_id)
    res = fit(r, TRUE)
    assert res.accelerometer is None
    assert np.abs(res.magnetometer.params.K - truth.mag.matrix).max() < 1e-3
    with pytest.raises(CalibrationInputError, match="no accelerometer readings"):
        fit(r, TRUE, fit_accelerometer=True)


def test_robust_fit_names_the_corrupted_readings():
    truth, probe = probe_for(4, Noise(10.0, 0.002), alpha0_deg=1.0)
    r = probe.readings(standard_36(), 20)
    bad = np.array([65, 66, 67, 300, 501])
    mag = r.mag.copy()
    mag[bad, 1] += 3000.0
    r = type(r)(
        r.alpha, r.theta, r.phi, mag, r.acc, r.temp_c, r.attitude_id, row=np.arange(720) + 2
    )
    plain = fit(r, TRUE)
    res = fit(r, TRUE, robust="soft_l1")
    named = {(d.triad, d.attitude_id, d.row) for d in res.downweighted}
    assert named == {("magnetometer", int(r.attitude_id[k]), int(k + 2)) for k in bad}
    err_plain = np.abs(plain.magnetometer.offset - truth.mag.offset).max()
    err_robust = np.abs(res.magnetometer.offset - truth.mag.offset).max()
    assert err_robust < 5.0 < err_plain
    huber = fit(r, TRUE, robust="huber")
    assert {d.row for d in huber.downweighted} == {int(k + 2) for k in bad}


def test_bad_requests_are_refused():
    _, probe = probe_for(5)
    r = probe.readings(standard_36(), 1)
    with pytest.raises(CalibrationInputError, match="absorbed by the sensitivities"):
        fit(r, TRUE, free=("total_field",))
    with pytest.raises(CalibrationInputError, match="unknown bench quantity 'roll'"):
        fit(r, TRUE, free="dip,roll")
    with pytest.raises(CalibrationInputError, match="unknown loss 'cauchy'"):
        fit(r, TRUE, robust="cauchy")
    with pytest.raises(
        CalibrationInputError, match="r.csv: too few attitudes: 4 found, at least 5"
    ):
        fit(r.subset(r.attitude_id < 4), TRUE, source="r.csv")


def test_single_zenith_angle_cannot_separate_dip_from_sensitivities():
    _, probe = probe_for(6, Noise(5.0, 0.001))
    design = np.array([(a, 90.0, p) for a in (0.0, 180.0) for p in range(0, 360, 60)])
    r = probe.readings(design, 3)
    with pytest.raises(NotIdentifiableError) as info:
        fit(r, TRUE, free=("dip", "alpha0"), source="r.csv")
    msg = str(info.value)
    assert "dip" in info.value.parameters
    assert "magnetometer sensitivity z" in info.value.parameters
    assert msg.startswith("r.csv: the 12 attitudes cannot tell apart magnetometer (")
    assert "two or more zenith angles" in msg and "\n" not in msg


def test_vertical_only_cannot_separate_offsets_from_the_z_axis():
    _, probe = probe_for(7, Noise(5.0, 0.001))
    design = np.array([(a, 0.0, p) for a in (0, 90, 180, 270) for p in (0, 90, 180, 270)], float)
    with pytest.raises(NotIdentifiableError) as info:
        fit(probe.readings(design, 2), TRUE, free=())
    assert {"magnetometer offset z", "magnetometer sensitivity z"} <= set(info.value.parameters)
    assert "reversal pairs" in str(info.value)


def test_verification_before_and_after_at_held_out_attitudes():
    truth, probe = probe_for(8, Noise(0.0, 0.0), alpha0_deg=4.0)
    res = fit(probe.readings(standard_36(), 2), TRUE)
    v = verify(probe.readings(heldout_36(), 3), res)
    s = v.summary()
    assert s["after"]["azimuth"]["max_abs"] < 1e-7
    assert s["after"]["zenith"]["max_abs"] < 1e-7
    assert s["after"]["toolface"]["max_abs"] < 1e-7
    assert s["after"]["total_field"]["max_abs"] < 1e-6
    assert s["after"]["dip"]["max_abs"] < 1e-7
    # The raw readings carry 0.5 deg misalignments and 300 nT offsets.
    assert s["before"]["azimuth"]["rms"] > 0.1
    assert s["before"]["total_field"]["rms"] > 50.0
    assert np.abs(v.mag_residual).max() < 1e-6
    assert v.n_readings.tolist() == [3] * 36
    d = v.to_dict()
    assert len(d["attitudes"]) == 36 and d["units"]["azimuth"] == "deg"


def test_an_inverted_axis_is_named():
    _, probe = probe_for(9, Noise(5.0, 0.001))
    r = probe.readings(standard_36(), 2)
    mag = r.mag.copy()
    mag[:, 1] *= -1.0
    r = type(r)(r.alpha, r.theta, r.phi, mag, r.acc, r.temp_c, r.attitude_id)
    with pytest.raises(CalibrationInputError, match="r.csv: magnetometer axis y reads against"):
        fit(r, TRUE, source="r.csv")


def test_robust_uncertainty_stays_honest_with_outliers():
    z = []
    rng = np.random.default_rng(12)
    for _ in range(25):
        truth = random_truth(rng)
        probe = SyntheticProbe(truth, Noise(20.0, 0.002), rng=rng, reference=TRUE)
        r = probe.readings(standard_36(), 10)
        mag = r.mag.copy()
        mag[rng.choice(len(r), 8, replace=False)] += rng.normal(0.0, 2000.0, (8, 3))
        r = type(r)(r.alpha, r.theta, r.phi, mag, r.acc, r.temp_c, r.attitude_id)
        t = fit(r, TRUE, robust="huber").magnetometer
        z.append((t.params.vector() - truth.mag.params.vector()) / t.sigma)
    assert 0.8 < np.std(z) < 1.2


def test_equatorial_field_along_the_tilt_axis_is_refused_after_the_fit():
    # Dip 0 and the bench zero 90 deg from north: with alpha 0/180 the field lies along the
    # turntable's tilt axis at every attitude and never gets a Z3 component.
    field = FieldReference(TRUE.total_nt, 0.0)
    _, probe = probe_for(10, alpha0_deg=90.0, field=field)
    with pytest.raises(NotIdentifiableError) as info:
        fit(probe.readings(standard_36(), 2), field)
    assert "magnetometer sensitivity z" in info.value.parameters
    # The fitted dip is zero up to rounding: its sign depends on the BLAS kernel, and a
    # person must never read "-0.00". Parse the numbers, compare with tolerances.
    shown = re.search(r"at the fitted dip (\S+) deg and alpha0 (\S+) deg", str(info.value))
    assert shown is not None, str(info.value)
    assert not shown.group(1).startswith("-0.00")
    assert float(shown.group(1)) == pytest.approx(0.0, abs=0.01)
    assert float(shown.group(2)) == pytest.approx(90.0, abs=0.01)
    assert "more azimuths" in str(info.value)
    # Close to it (alpha0 84 deg) the fit still finds the truth.
    truth, probe = probe_for(10, alpha0_deg=84.0, field=field)
    res = fit(probe.readings(standard_36(), 2), field)
    np.testing.assert_allclose(res.magnetometer.params.K, truth.mag.matrix, atol=1e-9)
