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
