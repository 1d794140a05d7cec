import numpy as np

from calibration.designs import heldout_36, standard_36, standard_72
from calibration.kinematics import dcm
from calibration.reference import FieldReference
from calibration.synthetic import Drift, Noise, ProbeTruth, SyntheticProbe, random_truth


def test_noiseless_sample_is_the_model():
    rng = np.random.default_rng(1)
    truth = random_truth(rng)
    ref = FieldReference(52_000.0, 67.0)
    probe = SyntheticProbe(truth, Noise(0.0, 0.0), rng=rng, reference=ref, alpha0_deg=12.0)
    mag, acc, temp = probe.sample(30.0, 60.0, 200.0, t=3.0)
    C = dcm(np.radians(42.0), np.radians(60.0), np.radians(200.0))
    np.testing.assert_allclose(mag, truth.mag.matrix @ C @ ref.field_vector() + truth.mag.offset)
    np.testing.assert_allclose(acc, truth.acc.matrix @ C @ ref.gravity_vector() + truth.acc.offset)
    assert temp == 25.0


def test_sample_many_equals_sample():
    truth = random_truth(np.random.default_rng(2))
    drift = Drift(
        temp0_c=20.0, ramp_c_per_s=0.1, mag_offset_per_c=[1, 2, 3], acc_scale_per_c=[1e-4, 0, 0]
    )
    a = SyntheticProbe(truth, Noise(5.0, 0.01), drift, rng=np.random.default_rng(7))
    b = SyntheticProbe(truth, Noise(5.0, 0.01), drift, rng=np.random.default_rng(7))
    design = standard_36()[:5]
    many = b.sample_many(design[:, 0], design[:, 1], design[:, 2], np.arange(5) * 10.0)
    for k, (al, th, ph) in enumerate(design):
        m, ac, tc = a.sample(al, th, ph, t=k * 10.0)
        # Same generator, same draws: noise 6 per sample in the same order.
        np.testing.assert_allclose(m, many[0][k], rtol=1e-12)
        np.testing.assert_allclose(ac, many[1][k], rtol=1e-12)
        assert tc == many[2][k]
    assert many[2][-1] == 20.0 + 0.1 * 40.0


def test_noise_has_the_stated_sigma():
    truth = ProbeTruth.ideal()
    probe = SyntheticProbe(truth, Noise(20.0, 0.003), rng=np.random.default_rng(0))
    mag, acc, _ = probe.sample_many(np.zeros(20000), np.full(20000, 45.0), np.zeros(20000))
    assert abs(mag.std(axis=0).mean() - 20.0) < 0.5
    assert abs(acc.std(axis=0).mean() - 0.003) < 1e-4


def test_truth_json_round_trip_is_exact():
    truth = random_truth(np.random.default_rng(3))
    back = ProbeTruth.from_json(truth.to_json())
    assert np.array_equal(back.mag.matrix, truth.mag.matrix)
    assert np.array_equal(back.acc.offset, truth.acc.offset)


def test_random_truth_has_the_requested_spread():
    rng = np.random.default_rng(4)
    ps = [random_truth(rng).mag.params for _ in range(400)]
    mis = np.degrees(np.concatenate([p.misalignment for p in ps]))
    sens = np.concatenate([p.sensitivity for p in ps])
    off = np.concatenate([p.offset for p in ps])
    assert 0.45 < mis.std() < 0.55
    assert 0.018 < sens.std() < 0.022 and abs(sens.mean() - 1) < 0.003
    assert 270 < off.std() < 330


def test_designs_have_reversal_pairs_and_are_distinct():
    d = standard_36()
    keys = {tuple(r) for r in d}
    assert len(keys) == 36
    for a, t, p in d:
        assert ((a + 180) % 360, t, p) in keys
        assert (a, 180 - t, (p + 180) % 360) in keys
    assert len({tuple(r) for r in standard_72()}) == 72
    held = {tuple(r) for r in heldout_36()}
    assert len(held) == 36 and not held & keys


def test_readings_from_design():
    probe = SyntheticProbe(random_truth(np.random.default_rng(5)), rng=np.random.default_rng(6))
    r = probe.readings(standard_36(), per_attitude=20)
    assert len(r) == 720 and r.n_attitudes == 36
    assert r.acc is not None and r.acc.shape == (720, 3)


def test_thermal_truth_is_evaluated_at_the_samples_temperature():
    from calibration.error_model import TriadParams
    from calibration.synthetic import random_thermal_truth

    rng = np.random.default_rng(8)
    truth = random_thermal_truth(rng)
    probe = SyntheticProbe(truth, Noise(0.0, 0.0), rng=rng, reference=FieldReference(50_000, 65))
    C = dcm(np.radians(30.0), np.radians(60.0), np.radians(200.0))
    for temp in (25.0, 90.0, 150.0):
        mag, acc, t = probe.sample(30.0, 60.0, 200.0, temp_c=temp)
        p = TriadParams.from_vector(truth.mag.params_at([temp])[0])
        np.testing.assert_allclose(mag, p.K @ C @ probe.reference.field_vector() + p.offset)
        assert t == temp
        many = probe.sample_many([30.0], [60.0], [200.0], temp_c=temp)
        np.testing.assert_allclose(many[0][0], mag, rtol=1e-12)
        np.testing.assert_allclose(many[1][0], acc, rtol=1e-12)
    # The drift is what random_thermal_truth promises: offsets 1-5 nT/degC (+ quadratic),
    # sensitivities 20-100 ppm/degC, misalignments about 0.001 deg/degC.
    c = truth.mag.temperature
    assert all(1.0 <= abs(c[f"offset_{a}"][0]) <= 5.0 for a in "xyz")
    assert all(c[f"offset_{a}"][1] != 0 for a in "xyz")
    assert all(20e-6 <= abs(c[f"sensitivity_{a}"][0]) <= 100e-6 for a in "xyz")
    assert all(abs(np.degrees(c[f"misalignment_{n}"][0])) < 0.005 for n in ("xy", "zx"))


def test_thermal_truth_json_round_trip_and_documented_units():
    import json

    from calibration.synthetic import random_thermal_truth

    truth = random_thermal_truth(np.random.default_rng(9))
    d = json.loads(truth.to_json())
    assert d["version"] == 2 and d["t_ref_c"] == 25.0
    # Misalignment coefficients are written in deg/degC, the parameters in radians inside.
    mxy = truth.mag.temperature["misalignment_xy"][0]
    assert d["magnetometer"]["temperature"]["misalignment_xy"][0] == np.degrees(mxy)
    back = ProbeTruth.from_json(truth.to_json())
    for t in (25.0, 77.0, 150.0):
        np.testing.assert_allclose(back.mag.params_at([t]), truth.mag.params_at([t]), rtol=1e-13)
        np.testing.assert_allclose(back.acc.params_at([t]), truth.acc.params_at([t]), rtol=1e-13)
    # A version 1 file (no temperature) still loads, temperature-independent.
    v1 = {"schema": "magbench.probe-truth", "version": 1,
          "magnetometer": d["magnetometer"] | {"temperature": {}},
          "accelerometer": d["accelerometer"]}
    assert not ProbeTruth.from_dict(v1).mag.thermal


def test_malformed_thermal_truth_is_one_line_naming_the_field():
    import json

    import pytest

    from calibration.errors import CalibrationInputError

    base = json.loads(ProbeTruth.ideal().to_json())
    cases = [
        ({"offset_x": "fast"}, "magnetometer.temperature.offset_x: expected a list"),
        ({"offset_x": []}, "magnetometer.temperature.offset_x: expected a list"),
        ({"offset_x": [1.0, True]}, "magnetometer.temperature.offset_x: expected a list"),
        ({"offset_x": [1, 2, 3, 4, 5]}, "expected a list of 1 to 4"),
        ({"offset_q": [1.0]}, "magnetometer.temperature.offset_q: unknown parameter"),
        ({"sensitivity_x": [-0.01]}, "sensitivity reaches zero"),
        ([1, 2], "magnetometer.temperature: expected an object"),
    ]
    for temp, message in cases:
        doc = json.loads(json.dumps(base))
        doc["magnetometer"]["temperature"] = temp
        with pytest.raises(CalibrationInputError) as info:
            ProbeTruth.from_dict(doc, "t.json")
        assert message in str(info.value) and "\n" not in str(info.value)
        assert str(info.value).startswith("t.json: ")
    doc = json.loads(json.dumps(base))
    doc["t_ref_c"] = "warm"
    with pytest.raises(CalibrationInputError, match="t_ref_c"):
        ProbeTruth.from_dict(doc, "t.json")
