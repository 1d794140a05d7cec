"""The temperature-dependent error model: terms, polynomials, the joint fit, refusals."""

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.designs import heldout_36, standard_36
from calibration.error_model import PARAM_NAMES
from calibration.errors import CalibrationInputError, NotIdentifiableError
from calibration.fit import fit
from calibration.readings import Readings, concatenate
from calibration.reference import FieldReference
from calibration.result import CalibrationResult
from calibration.synthetic import Noise, SyntheticProbe, random_thermal_truth, random_truth
from calibration.thermal import (
    Degrees,
    derivative_jacobian,
    find_plateaus,
    model_at,
    model_jacobian,
    parse_degrees,
)
from calibration.thermal_result import ThermalTriad

TRUE = FieldReference(50_000.0, 65.0)
DATA = Path(__file__).parent / "data"
PLATEAUS = (25.0, 60.0, 110.0, 150.0)

degrees_st = st.builds(Degrees, st.integers(0, 3), st.integers(0, 3), st.integers(0, 3))


def thermal_run(seed, plateaus=PLATEAUS, per=6, truth=None, noise=None, design=None):
    rng = np.random.default_rng(seed)
    truth = random_thermal_truth(rng) if truth is None else truth
    noise = Noise(10.0, 0.002, 0.05) if noise is None else noise
    probe = SyntheticProbe(truth, noise, rng=rng, reference=TRUE, alpha0_deg=2.0)
    design = standard_36() if design is None else design
    parts = [probe.readings(design, per, temp_c=t) for t in plateaus]
    return truth, probe, concatenate(parts)


@settings(max_examples=40, deadline=None)
@given(degrees_st, st.integers(0, 10_000), st.floats(-100.0, 150.0))
def test_polynomial_evaluation_and_derivatives(degrees, seed, dt):
    terms = degrees.terms()
    c = np.random.default_rng(seed).standard_normal(len(terms))
    K, o = model_at(c, terms, [dt])
    # Direct sum, term by term.
    aug = np.zeros((3, 4))
    for t, ct in zip(terms, c, strict=True):
        aug[t.row, t.col] += ct * dt**t.power
    np.testing.assert_allclose(K[0], aug[:, :3], rtol=1e-12, atol=1e-12 * (1 + abs(dt)) ** 3)
    np.testing.assert_allclose(o[0], aug[:, 3], rtol=1e-12, atol=1e-12 * (1 + abs(dt)) ** 3)
    # The model is linear in the coefficients: the Jacobian reproduces it exactly.
    flat = np.concatenate([K[0].ravel(), o[0]])
    np.testing.assert_allclose(model_jacobian(terms, dt) @ c, flat, rtol=1e-10, atol=1e-8)
    # d/dT against a central difference.
    h = 1e-3
    Kp, op = model_at(c, terms, [dt + h])
    Km, om = model_at(c, terms, [dt - h])
    fd = np.concatenate([(Kp - Km)[0].ravel(), (op - om)[0]]) / (2 * h)
    np.testing.assert_allclose(derivative_jacobian(terms, dt) @ c, fd, rtol=1e-5, atol=1e-5)


def test_terms_are_ordered_constant_first_and_counted_per_group():
    d = Degrees(offset=2, sensitivity=1, misalignment=1)
    terms = d.terms()
    assert [(t.row, t.col, t.power) for t in terms[:12]] == [
        (i, j, 0) for i in range(3) for j in range(3)
    ] + [(i, 3, 0) for i in range(3)]
    assert len(terms) == 12 + 12 + 3  # dT for all 12, dT^2 for the 3 offsets
    assert Degrees().terms() == terms[:12]
    assert terms[-1].label("magnetometer") == "magnetometer offset z dT^2"


def test_degrees_parse():
    assert parse_degrees("auto") is None
    assert parse_degrees("2,1,1") == Degrees(2, 1, 1)
    assert parse_degrees("offset=2, misalignment=1") == Degrees(2, 0, 1)
    for bad in ("2,1", "x", "offset=9", "offset=1,offset=2", "speed=1", "-1,0,0"):
        with pytest.raises(CalibrationInputError) as info:
            parse_degrees(bad)
        assert "\n" not in str(info.value)


def test_degree_zero_is_todays_model():
    # tests/data/result_v1.json was written by main's fitter (before the temperature model)
    # from exactly these readings; the degree-0 case of the new code must give the same.
    old = CalibrationResult.from_json((DATA / "result_v1.json").read_text())
    assert old.version == 1 and old.temperature is None
    rng = np.random.default_rng(10)
    truth = random_truth(rng)
    probe = SyntheticProbe(truth, Noise(10.0, 0.002), rng=rng, reference=TRUE, alpha0_deg=2.0)
    r = probe.readings(standard_36(), 5)
    new = fit(r, FieldReference(50_000.0, 65.2))
    assert new.temperature is not None and new.temperature.constant
    for name in ("magnetometer", "accelerometer"):
        a, b = old.triads()[name], new.triads()[name]
        np.testing.assert_allclose(b.matrix, a.matrix, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(b.offset, a.offset, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(b.sigma, a.sigma, rtol=1e-6)
        assert b.residuals.dof == a.residuals.dof
    assert new.dip == pytest.approx(old.dip, abs=1e-10)
    assert new.alpha0 == pytest.approx(old.alpha0, abs=1e-10)
    # And the same readings with every degree asked to be 0 explicitly: the same again.
    again = fit(r, FieldReference(50_000.0, 65.2), degrees=Degrees())
    np.testing.assert_allclose(again.magnetometer.matrix, new.magnetometer.matrix, rtol=1e-12)


def z_scores(res, truth, temps):
    out = []
    for name, tr in (("magnetometer", truth.mag), ("accelerometer", truth.acc)):
        for t in temps:
            est = res.triad_at(name, t)
            out.append((est.params.vector() - tr.params_at([t])[0]) / est.sigma)
    return np.concatenate(out)


def test_a_thermal_probe_is_recovered_within_its_k2_uncertainty():
    z = []
    for seed in (1, 2, 3):
        truth, _, r = thermal_run(seed)
        res = fit(r, FieldReference(50_000.0, 65.2))
        tm = res.temperature
        assert tm is not None and tm.choice == "bic"
        mag = tm.triads["magnetometer"].degrees
        assert mag.offset == 2 and mag.sensitivity >= 1  # the truth's own degrees
        assert tm.valid_c[0] == pytest.approx(25.0, abs=0.5)
        assert tm.valid_c[1] == pytest.approx(150.0, abs=0.5)
        assert [round(p.mean_c) for p in tm.plateaus] == [25, 60, 110, 150]
        assert all(p.error is None for p in tm.plateaus)
        assert np.degrees(res.alpha0) == pytest.approx(2.0, abs=0.01)
        z.append(z_scores(res, truth, (85.0, 130.0)))
    z = np.concatenate(z)
    # 144 parameter values at temperatures between the plateaus: about 95 % within k=2
    # (a binomial 95 % would put fewer than 128 inside with probability < 1e-3).
    assert np.mean(np.abs(z) <= 2.0) >= 0.89
    assert np.abs(z).max() < 4.5


def test_tempco_is_the_derivative_of_the_parameters():
    truth, _, r = thermal_run(4, per=3)
    res = fit(r, TRUE, degrees="2,1,1")
    th = res.temperature.triads["magnetometer"]
    value, sigma = th.tempco_at(80.0)
    h = 0.5
    fd = (th.params_at(80.0 + h)[0].vector() - th.params_at(80.0 - h)[0].vector()) / (2 * h)
    np.testing.assert_allclose(value, fd, rtol=1e-4, atol=1e-10)
    assert np.all(sigma > 0)
    # Offsets' drift recovered: the truth's slope at 80 deg C within 4 sigma.
    c = truth.mag.temperature
    for k, ax in enumerate("xyz"):
        lin, quad = c[f"offset_{ax}"]
        true_slope = lin + 2 * quad * (80.0 - 25.0)
        assert abs(value[9 + k] - true_slope) < 4 * sigma[9 + k]


def test_a_temperature_independent_probe_gets_degree_zero():
    rng = np.random.default_rng(5)
    truth, _, r = thermal_run(5, truth=random_truth(rng))
    res = fit(r, TRUE)
    for t in res.temperature.triads.values():
        assert t.degrees == Degrees()


def test_unsupported_degree_is_refused_naming_the_terms():
    _, _, r = thermal_run(6, plateaus=(25.0, 150.0), per=2)
    with pytest.raises(NotIdentifiableError) as info:
        fit(r, TRUE, degrees=Degrees(offset=2, sensitivity=1, misalignment=1))
    msg = str(info.value)
    assert "\n" not in msg
    assert "2 temperature plateaus (25.0, 150.0 deg C)" in msg
    assert "offset (degree 2)" in msg and "3 or more distinct temperatures" in msg
    assert "magnetometer offset x dT^2" in info.value.parameters
    assert "accelerometer offset z dT^2" in info.value.parameters
    assert not any("sensitivity" in p for p in info.value.parameters)
    # Linear from two plateaus is supported, and the automatic choice stays within it.
    assert fit(r, TRUE, degrees="1,1,1").temperature.triads["magnetometer"].degrees.highest == 1
    auto = fit(r, TRUE)
    assert all(t.degrees.highest <= 1 for t in auto.temperature.triads.values())


def test_readings_without_temperature_are_refused_by_a_thermal_fit():
    _, _, r = thermal_run(7, per=2)
    bare = Readings(r.alpha, r.theta, r.phi, r.mag, r.acc, None, r.attitude_id, r.row + 2)
    for degrees in ("auto", Degrees(1, 0, 0)):
        with pytest.raises(CalibrationInputError) as info:
            fit(bare, TRUE, degrees=degrees)
        assert "temp_c" in str(info.value) and "\n" not in str(info.value)
    temp = r.temp_c.copy()
    temp[40] = np.nan
    holed = Readings(r.alpha, r.theta, r.phi, r.mag, r.acc, temp, r.attitude_id, r.row + 2)
    with pytest.raises(CalibrationInputError, match="row 42: temp_c is nan"):
        fit(holed, TRUE, degrees="auto")
    # The default fit without temperatures is the room-temperature one, as before.
    assert fit(bare, TRUE).temperature is None


def test_thermal_result_json_round_trip_and_v1_still_loads():
    truth, _, r = thermal_run(8, per=3)
    res = fit(r, TRUE)
    text = res.to_json()
    d = json.loads(text)
    assert d["version"] == 2 and d["temperature"]["choice"] == "bic"
    assert d["temperature"]["magnetometer"]["coefficients"][12]["unit"] == "1/degC"
    back = CalibrationResult.from_json(text)
    for name in ("magnetometer", "accelerometer"):
        a, b = res.temperature.triads[name], back.temperature.triads[name]
        assert a.degrees == b.degrees
        np.testing.assert_array_equal(a.coefficients, b.coefficients)
        np.testing.assert_array_equal(a.covariance, b.covariance)
    assert back.temperature.valid_c == res.temperature.valid_c
    assert len(back.temperature.plateaus) == 4
    p0, q0 = res.temperature.plateaus[0], back.temperature.plateaus[0]
    np.testing.assert_allclose(
        q0.params["magnetometer"].vector(), p0.params["magnetometer"].vector(), rtol=1e-12
    )
    # Tampered coefficients list: one line naming the field.
    d["temperature"]["magnetometer"]["coefficients"].pop()
    with pytest.raises(CalibrationInputError) as info:
        CalibrationResult.from_dict(d, "r.json")
    assert str(info.value).startswith("r.json: temperature.magnetometer: coefficients")


def test_parameters_at_a_temperature_agree_with_the_plateau_fits():
    _, _, r = thermal_run(9, per=6)
    res = fit(r, TRUE)
    for p in res.temperature.plateaus:
        joint = res.triad_at("magnetometer", p.mean_c)
        alone = p.params["magnetometer"].vector()
        # The plateau alone is far noisier than the joint model: compare within its sigma.
        assert np.all(np.abs(joint.params.vector() - alone) < 5 * p.sigma["magnetometer"])
        assert p.joint_rms["magnetometer"] == pytest.approx(10.0, rel=0.1)


def test_plateaus_are_split_at_temperature_gaps():
    t = np.array([25.1, 24.9, 150.2, 60.0, 59.8, 149.9, 25.0])
    p = find_plateaus(t)
    assert len(p) == 3 and list(p.label) == [0, 0, 2, 1, 1, 2, 0]
    assert p.mean_c[1] == pytest.approx(59.9)


def test_thermal_triad_refuses_coefficients_of_the_wrong_size():
    with pytest.raises(CalibrationInputError, match="has 27 coefficients"):
        ThermalTriad("magnetometer", Degrees(2, 1, 1), np.zeros(12), np.eye(12), 25.0)


def test_parameter_names_are_the_physical_ones():
    assert PARAM_NAMES[9:] == ("offset_x", "offset_y", "offset_z")


def test_held_out_attitudes_at_held_out_temperatures_are_corrected(tmp_path):
    from calibration.correct import correct

    truth, probe, r = thermal_run(11, per=5)
    res = fit(r, TRUE)
    held = concatenate([probe.readings(heldout_36(), 3, temp_c=t) for t in (85.0, 130.0, 175.0)])
    out = correct(res, held)
    err = np.degrees(np.angle(np.exp(1j * (out.azimuth - held.alpha - res.alpha0))))
    inside = ~out.out_of_range
    # 175 deg C lies outside 25..150: flagged, and only those.
    np.testing.assert_array_equal(out.out_of_range, held.temp_c > 151.0)
    tilted = np.degrees(out.zenith) > 10
    assert np.sqrt(np.mean(err[inside & tilted] ** 2)) < 0.1
    np.testing.assert_allclose(np.degrees(out.zenith), np.degrees(held.theta), atol=0.2)
    # A room-temperature calibration on the same readings misses by far more.
    room = fit(r.subset(r.temp_c < 30.0), TRUE)
    out_room = correct(room, held)
    err_room = np.degrees(np.angle(np.exp(1j * (out_room.azimuth - held.alpha - room.alpha0))))
    assert np.sqrt(np.mean(err_room[inside & tilted] ** 2)) > 2 * np.sqrt(
        np.mean(err[inside & tilted] ** 2)
    )
    assert out_room.out_of_range.all()  # 25 deg C only: everything else is outside
    # A thermal calibration given readings without temperature: one line.
    bare = Readings(held.alpha, held.theta, held.phi, held.mag, held.acc)
    with pytest.raises(CalibrationInputError, match="temp_c"):
        correct(res, bare)


def test_a_v1_result_corrects_readings_without_a_range():
    from calibration.correct import correct

    old = CalibrationResult.from_json((DATA / "result_v1.json").read_text())
    rng = np.random.default_rng(10)
    truth = random_truth(rng)
    probe = SyntheticProbe(truth, Noise(10.0, 0.002), rng=rng, reference=TRUE, alpha0_deg=2.0)
    r = probe.readings(heldout_36(), 2)
    out = correct(old, r)
    assert out.valid_c is None and not out.out_of_range.any()
    err = np.degrees(np.angle(np.exp(1j * (out.azimuth - r.alpha - old.alpha0))))
    assert np.sqrt(np.mean(err**2)) < 0.1


@settings(max_examples=5, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(-60.0, 60.0))
def test_temperature_terms_of_a_temperature_independent_probe_vanish(seed, alpha0_deg):
    # Noiseless: the degree-(1,1,1) fit must put the whole truth in the constant terms,
    # identical to the room-temperature fit of the same readings.
    rng = np.random.default_rng(seed)
    truth = random_truth(rng)
    probe = SyntheticProbe(truth, Noise(0.0, 0.0), rng=rng, reference=TRUE, alpha0_deg=alpha0_deg)
    r = concatenate([probe.readings(standard_36(), 1, temp_c=t) for t in (25.0, 90.0, 150.0)])
    room = fit(r, FieldReference(50_000.0, 64.0), degrees=Degrees())
    lin = fit(r, FieldReference(50_000.0, 64.0), degrees=Degrees(1, 1, 1))
    th = lin.temperature.triads["magnetometer"]
    np.testing.assert_allclose(th.coefficients[12:], 0.0, atol=1e-9)
    np.testing.assert_allclose(lin.magnetometer.params.K, truth.mag.matrix, atol=1e-9)
    np.testing.assert_allclose(room.magnetometer.params.K, truth.mag.matrix, atol=1e-9)
    np.testing.assert_allclose(lin.magnetometer.offset, room.magnetometer.offset, atol=1e-6)
    assert abs(np.degrees(lin.dip - room.dip)) < 1e-8


def test_robust_thermal_fit_names_outliers_and_keeps_the_degrees():
    # Gross outliers must not buy (or cost) polynomial degrees: the automatic choice is
    # made on the readings the robust fit keeps.
    truth, _, r = thermal_run(3, per=4)
    mag = r.mag.copy()
    mag[[5, 300, 500]] += 2000.0
    bad = Readings(r.alpha, r.theta, r.phi, mag, r.acc, r.temp_c, r.attitude_id, r.row)
    res = fit(bad, TRUE, robust="soft_l1")
    assert res.temperature.triads["magnetometer"].degrees == Degrees(2, 1, 1)
    assert sorted({d.row for d in res.downweighted if d.triad == "magnetometer"}) == [5, 300, 500]
    est = res.triad_at("magnetometer", 85.0)
    z = (est.params.vector() - truth.mag.params_at([85.0])[0]) / est.sigma
    assert np.abs(z).max() < 4.5


def _paths(o, p=()):
    yield p
    if isinstance(o, dict):
        for k, v in o.items():
            yield from _paths(v, p + (k,))
    elif isinstance(o, list) and o:
        yield from _paths(o[0], p + (0,))


def test_every_field_of_a_damaged_temperature_block_gives_one_line():
    _, _, r = thermal_run(8, per=2)
    doc = fit(r, TRUE).to_dict()
    hostile = [None, "x", -1, 1e308, float("nan"), [], {}, [1], True]
    for path in _paths(doc["temperature"]):
        for value in hostile:
            d = json.loads(json.dumps(doc))
            if not path:
                d["temperature"] = value
            else:
                o = d["temperature"]
                for k in path[:-1]:
                    o = o[k]
                o[path[-1]] = value
            try:
                CalibrationResult.from_dict(d, "r.json")
            except CalibrationInputError as exc:
                assert "\n" not in str(exc) and str(exc).startswith("r.json: "), (path, value)
