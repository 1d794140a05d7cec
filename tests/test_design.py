"""Designed attitude sets (calibration.design): additive information, reversal pairs kept,
predicted U against the fitter's reported uncertainty and against Monte Carlo fits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.azimuth import azimuth, wrap_pi, zenith_toolface
from calibration.design import (
    DesignInputError,
    DesignModel,
    Predictor,
    TargetUnreachableError,
    check_reversals,
    evaluate,
    partners,
    reversal_sets,
    select,
)
from calibration.designs import heldout_36, standard_36
from calibration.error_model import physical_jacobian
from calibration.fit import fit
from calibration.reference import FieldReference
from calibration.synthetic import Noise, SyntheticProbe, random_thermal_truth, random_truth
from calibration.thermal import Degrees

REF = FieldReference(50_000.0, 70.0)
MODEL = DesignModel(REF, mag_noise_nt=10.0, acc_noise_ms2=0.002, alpha0_deg=5.0)
PRED = Predictor(MODEL, heldout_36())
BASES = np.array([(a, t, p) for a in (0, 45, 90, 135) for t in (15, 30, 45, 60, 75, 90)
                  for p in range(0, 360, 30)], dtype=float)
SETS = reversal_sets(BASES)
QUICK = np.vstack([partners(b) for b in ((0, 45, 0), (60, 90, 120), (120, 60, 240))])


def _cost(design: np.ndarray, readings: int) -> float:
    return float(len(design) * (1.5 + readings / 100.0))


def test_reversal_sets_are_closed_and_unique():
    for s in SETS:
        check_reversals(s)  # each set holds every partner of each of its attitudes
        assert len(s) == 4
    keys = {frozenset(map(tuple, np.round(s, 6))) for s in SETS}
    assert len(keys) == len(SETS)
    # (a, t, p) and (a + 180, t, p) are one set: 4 azimuths of 8 would give the same count
    assert len(SETS) == 4 * 5 * 12 + 4 * 6  # theta 90: phi and phi + 180 are one set


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(0, len(SETS) - 1), min_size=2, max_size=8, unique=True),
       st.integers(1, 7), st.integers(1, 60))
def test_information_is_additive(picks, split, readings):
    split = min(split, len(picks) - 1)
    a = np.vstack([SETS[i] for i in picks[:split]])
    b = np.vstack([SETS[i] for i in picks[split:]])
    both = PRED.information(np.vstack([a, b]), readings)
    parts = PRED.information(a, readings) + PRED.information(b, readings)
    np.testing.assert_allclose(both.mag, parts.mag, rtol=1e-9, atol=1e-12 * np.abs(both.mag).max())
    np.testing.assert_allclose(both.acc, parts.acc, rtol=1e-9, atol=1e-12 * np.abs(both.acc).max())
    # twice the readings is twice the information
    twice = PRED.information(a, 2 * readings)
    np.testing.assert_allclose(twice.mag, 2 * PRED.information(a, readings).mag, rtol=1e-9)


def test_a_design_without_a_reversal_partner_is_refused():
    design = standard_36()
    with pytest.raises(DesignInputError, match="lacks its (azimuth|zenith) reversal"):
        evaluate(PRED, design[1:], 20)
    evaluate(PRED, design, 20)  # the whole set is accepted
    # the azimuth partner alone is not enough when both reversals are asked for
    only_az = np.array([(0, 30, 0), (180, 30, 0), (0, 60, 90), (180, 60, 90)], dtype=float)
    with pytest.raises(DesignInputError, match="zenith reversal"):
        check_reversals(only_az)


def test_too_few_attitudes_are_refused_naming_parameters():
    with pytest.raises(DesignInputError, match="cannot separate magnetometer"):
        evaluate(PRED, SETS[0], 20)


def test_a_stricter_condition_limit_names_the_weak_parameters():
    q12 = evaluate(PRED, QUICK, 20)
    limit = 0.9 * q12.condition
    with pytest.raises(DesignInputError) as exc:
        evaluate(PRED, QUICK, 20, max_condition=limit)
    msg = str(exc.value)
    assert f"at most {limit:g}" in msg
    assert "cannot separate the parameters" not in msg
    assert "cannot separate magnetometer" in msg or "cannot separate accelerometer" in msg


@settings(max_examples=20, deadline=None)
@given(st.lists(st.integers(0, len(SETS) - 1), min_size=1, max_size=6, unique=True))
def test_predicted_u_falls_as_attitudes_are_added(picks):
    info = PRED.information(QUICK, 20)
    before = PRED.u(info)
    for i in picks:
        info = info + PRED.information(SETS[i], 20)
        after = PRED.u(info)
        for q in ("azimuth", "zenith", "toolface"):
            b, a = before.per_point(q), after.per_point(q)
            ok = np.isfinite(b)
            assert np.all(a[ok] <= b[ok] * (1 + 1e-9))
        before = after


def test_standard_36_is_orthogonal_and_quick_12_is_not_better():
    s36 = evaluate(PRED, standard_36(), 20)
    assert s36.condition < 1.1  # nearly orthogonal, as fit reports it (1.0 at alpha0 0)
    q12 = evaluate(PRED, QUICK, 20)
    assert q12.u.of("azimuth") > s36.u.of("azimuth")


def _fitter_sigmas(res, names=("magnetometer", "accelerometer")):
    return [res.triads()[n].sigma for n in names]


def test_predicted_sigmas_match_the_fitter():
    rng = np.random.default_rng(7)
    G = np.zeros((12, 12))
    G[:9, :9] = physical_jacobian(np.eye(3))  # at K = I: the physical parameters' Jacobian
    G[9:, 9:] = np.eye(3)
    cm, ca = PRED.covariance(PRED.information(standard_36(), 20))
    predicted = [np.sqrt(np.diag(G @ c[:12, :12] @ G.T)) for c in (cm, ca)]
    for _ in range(3):
        truth = random_truth(rng, 0.5, 0.02, 300.0)
        probe = SyntheticProbe(truth, Noise(10.0, 0.002), rng=rng, reference=REF,
                               alpha0_deg=5.0)
        res = fit(probe.readings(standard_36(), 20), REF, alpha0_deg=5.0)
        for got, want in zip(_fitter_sigmas(res), predicted, strict=True):
            np.testing.assert_allclose(got, want, rtol=0.15)
        assert res.bench["alpha0"].sigma == pytest.approx(np.sqrt(cm[13, 13]), rel=0.15)
        assert res.bench["dip"].sigma == pytest.approx(np.sqrt(cm[12, 12]), rel=0.15)


def test_predicted_thermal_coefficients_match_the_fitter():
    temps = (25.0, 70.0, 110.0, 150.0)
    degrees = Degrees(2, 1, 1)
    model = DesignModel(REF, 10.0, 0.002, alpha0_deg=5.0, degrees=degrees, plateaus_c=temps)
    pred = Predictor(model, heldout_36(), (85.0, 130.0))
    design = QUICK
    cm, ca = pred.covariance(pred.information(design, 20))
    rng = np.random.default_rng(3)
    probe = SyntheticProbe(random_thermal_truth(rng), Noise(10.0, 0.002), rng=rng,
                           reference=REF, alpha0_deg=5.0)
    from calibration.readings import concatenate

    readings = concatenate([probe.readings(design, 20, temp_c=t) for t in temps])
    res = fit(readings, REF, alpha0_deg=5.0, degrees=degrees)
    assert res.temperature is not None
    for name, c in (("magnetometer", cm), ("accelerometer", ca)):
        got = np.sqrt(np.diag(res.temperature.triads[name].covariance))
        want = np.sqrt(np.diag(c))[: got.size]
        np.testing.assert_allclose(got, want, rtol=0.15)
    u = pred.u(pred.information(design, 20))
    assert u.azimuth.shape == (heldout_36().shape[0] * 2,)  # each attitude at 85 and 130


def test_predicted_azimuth_u_matches_monte_carlo_fits():
    """The spread of the held-out azimuth error of many fits is what U says (k=2)."""
    rng = np.random.default_rng(11)
    u = evaluate(PRED, standard_36(), 10).u
    env = heldout_36()
    zs = []
    for _ in range(60):
        truth = random_truth(rng, 0.5, 0.02, 300.0)
        probe = SyntheticProbe(truth, Noise(10.0, 0.002), rng=rng, reference=REF,
                               alpha0_deg=5.0)
        res = fit(probe.readings(standard_36(), 10), REF, alpha0_deg=5.0)
        exact = SyntheticProbe(truth, Noise(1e-9, 1e-12), rng=rng, reference=REF,
                               alpha0_deg=5.0).readings(env, 1)
        b = (exact.mag - res.magnetometer.offset) @ res.magnetometer.matrix.T
        assert res.accelerometer is not None and exact.acc is not None
        a = (exact.acc - res.accelerometer.offset) @ res.accelerometer.matrix.T
        th, ph = zenith_toolface(a)
        err = np.degrees(wrap_pi(azimuth(b, th, ph) - (exact.alpha + res.alpha0)))
        zs.append(err / (u.azimuth / 2.0))
    ratio = float(np.sqrt(np.mean(np.square(zs))))
    assert ratio == pytest.approx(1.0, abs=0.15)


def test_select_reaches_the_target_with_reversal_sets():
    d = select(PRED, BASES, 20, _cost, {"azimuth": 0.02})
    assert d.u.of("azimuth") <= 0.02
    check_reversals(d.attitudes_deg)
    assert d.condition <= 30.0
    assert d.time_s == pytest.approx(_cost(d.attitudes_deg, 20))
    # cheaper than the standard 36 at the same readings, which also meets the target
    assert evaluate(PRED, standard_36(), 20).u.of("azimuth") <= 0.02
    assert d.time_s < _cost(standard_36(), 20)
    # a tighter target needs at least as much time
    tight = select(PRED, BASES, 20, _cost, {"azimuth": 0.012})
    assert tight.u.of("azimuth") <= 0.012 and tight.time_s >= d.time_s


def test_unreachable_target_says_the_best_reachable():
    with pytest.raises(TargetUnreachableError, match=r"at best U\(azimuth\) 0\.\d+ deg"):
        select(PRED, BASES[:30], 5, _cost, {"azimuth": 0.0005})
    with pytest.raises(DesignInputError, match="unknown quantity"):
        select(PRED, BASES, 5, _cost, {"inclination": 0.1})
