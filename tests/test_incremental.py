"""calibration.incremental: attitude by attitude, it ends where calibration.fit ends, says
when it cannot yet tell the parameters apart, and its predicted U is the scatter a user
would see at the held-out attitudes."""

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.designs import heldout_36, standard_36, standard_72
from calibration.errors import CalibrationInputError
from calibration.fit import fit
from calibration.incremental import IncrementalFit
from calibration.reference import FieldReference
from calibration.synthetic import Noise, SyntheticProbe, random_truth
from calibration.verify import verify

REF = FieldReference(50_000.0, 65.0)
ENVELOPE = heldout_36()[:8]


def run(inc, att, readings):
    pred = None
    for k in range(len(att)):
        sel = readings.attitude_id == k
        pred = inc.add(*att[k], readings.mag[sel], readings.acc[sel])
    return pred


def fitted_vector(triad):
    return np.concatenate([triad.params.K.ravel(), triad.offset])


@settings(max_examples=8, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(-170.0, 170.0))
def test_the_last_update_agrees_with_the_full_fit(seed, alpha0_deg):
    rng = np.random.default_rng(seed)
    truth = random_truth(rng)
    probe = SyntheticProbe(truth, Noise(10.0, 0.002), rng=rng, reference=REF,
                           alpha0_deg=alpha0_deg)
    att = standard_72()
    rng.shuffle(att)
    readings = probe.readings(att, 20)
    pred = run(IncrementalFit(REF, ENVELOPE), att, readings)
    full = fit(readings, REF)
    mag, acc = pred.magnetometer, pred.accelerometer
    # every parameter within 1 % of its own standard uncertainty
    assert np.all(np.abs(mag.x[:12] - fitted_vector(full.magnetometer)) <= 0.01 * mag.std[:12])
    assert np.all(np.abs(acc.x - fitted_vector(full.accelerometer)) <= 0.01 * acc.std)
    assert abs(math.remainder(mag.value("alpha0") - full.alpha0, 2 * math.pi)) <= 0.01 * mag.std[13]
    assert abs(mag.value("dip") - full.dip) <= 0.01 * mag.std[12]
    # and the same uncertainties (to 1 %)
    assert full.bench["alpha0"].sigma == pytest.approx(mag.std[13], rel=0.01)
    assert np.allclose(np.sqrt(np.diag(full.magnetometer.covariance))[9:], mag.std[9:12],
                       rtol=0.01)


def test_not_identifiable_before_the_minimum_set_and_names_what_is_missing():
    rng = np.random.default_rng(7)
    probe = SyntheticProbe(random_truth(rng), Noise(10.0, 0.002), rng=rng, reference=REF)
    att = standard_36()  # written order: the first six share alpha 0 and theta 30
    readings = probe.readings(att, 10)
    inc = IncrementalFit(REF, ENVELOPE)
    seen = []
    for k in range(len(att)):
        sel = readings.attitude_id == k
        seen.append(inc.add(*att[k], readings.mag[sel], readings.acc[sel]))
    for p in seen[:4]:
        assert not p.identifiable and "at least 5 needed" in p.reason
        assert p.u_az_deg is None and p.magnetometer is None
    # five and six attitudes on one cone cannot separate the triads: the reason says which
    assert not seen[5].identifiable and "cannot tell apart" in seen[5].reason
    assert "magnetometer" in seen[5].reason or "accelerometer" in seen[5].reason
    first = next(i for i, p in enumerate(seen) if p.identifiable)
    # the fit itself refuses the same attitudes, and accepts the first identifiable set
    sub = readings.subset(readings.attitude_id < first)
    with pytest.raises(CalibrationInputError):
        fit(sub, REF)
    fit(readings.subset(readings.attitude_id <= first), REF)
    last = seen[-1]
    assert last.identifiable and last.u_az_deg < seen[first].u_az_deg


def test_predicted_u_covers_the_errors_seen_at_the_held_out_attitudes():
    # one probe, many runs: the corrected held-out errors (noise-free held-out readings,
    # so only the calibration's own error is left) fall within U (k=2) about 95 % of the time
    rng = np.random.default_rng(11)
    truth = random_truth(rng)
    envelope = heldout_36()[::6]
    att = standard_36()
    inside, total = 0, 0
    clean = SyntheticProbe(truth, Noise(0.0, 0.0), rng=rng, reference=REF, alpha0_deg=5.0)
    held = clean.readings(envelope, 1)
    for _ in range(40):
        probe = SyntheticProbe(truth, Noise(30.0, 0.005), rng=rng, reference=REF,
                               alpha0_deg=5.0)
        readings = probe.readings(att, 10)
        pred = run(IncrementalFit(REF, envelope), att, readings)
        v = verify(held, fit(readings, REF), REF)
        for q, u in (("azimuth", pred.u_az_deg), ("zenith", pred.u_zen_deg),
                     ("toolface", pred.u_tf_deg)):
            e = np.abs(v.after.get(q))
            e = e[np.isfinite(e)]
            inside += int(np.sum(e <= u))
            total += e.size
    assert 0.85 <= inside / total <= 1.0


@pytest.mark.parametrize("mag, acc, expected", [
    (np.zeros((5, 2)), np.zeros((5, 3)), "magnetometer: expected"),
    (np.zeros((5, 3)), np.zeros((4, 3)), "accelerometer: expected (5, 3)"),
    (np.full((5, 3), np.nan), np.zeros((5, 3)), "must be finite"),
    (np.zeros((5, 3)), None, "accelerometer: readings needed"),
])
def test_bad_readings_are_refused_in_one_line(mag, acc, expected):
    inc = IncrementalFit(REF, ENVELOPE)
    with pytest.raises(CalibrationInputError, match=re.escape(expected)):
        inc.add(0.0, 30.0, 0.0, mag, acc)
    assert inc.n_attitudes == 0


def test_an_empty_envelope_is_refused():
    with pytest.raises(CalibrationInputError, match="envelope"):
        IncrementalFit(REF, np.zeros((0, 3)))


def test_a_magnetometer_only_fit_predicts_the_azimuth_alone():
    rng = np.random.default_rng(5)
    probe = SyntheticProbe(random_truth(rng), Noise(10.0, 0.002), rng=rng, reference=REF)
    att = standard_36()
    readings = probe.readings(att, 10)
    both = run(IncrementalFit(REF, ENVELOPE), att, readings)
    inc = IncrementalFit(REF, ENVELOPE, fit_accelerometer=False)
    pred = None
    for k in range(len(att)):
        pred = inc.add(*att[k], readings.mag[readings.attitude_id == k])
    assert pred is not None and pred.identifiable and pred.accelerometer is None
    assert pred.u_zen_deg is None and pred.u_tf_deg is None
    # the same magnetometer solution; without the accelerometer's share the U is no larger
    assert np.allclose(pred.magnetometer.x, both.magnetometer.x, rtol=1e-9, atol=1e-9)
    assert 0.0 < pred.u_az_deg <= both.u_az_deg * (1.0 + 1e-9)
