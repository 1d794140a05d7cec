"""Fitting in a varying field: a told variation, blocks of floated field, the result."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.designs import standard_36
from calibration.errors import CalibrationInputError, NotIdentifiableError
from calibration.fit import fit
from calibration.kinematics import dcm
from calibration.readings import Readings, concatenate
from calibration.reference import FieldReference
from calibration.result import CalibrationResult
from calibration.synthetic import Noise, SyntheticProbe, random_thermal_truth, random_truth

SITE = FieldReference(50_000.0, 65.0)
NOISY = Noise(10.0, 0.002)


def ramp(t: np.ndarray) -> np.ndarray:
    """A 200 nT storm ramp over the 6-minute run (north, east and down)."""
    s = np.asarray(t, float)[:, None] / 360.0
    return np.asarray(s * np.array([150.0, 60.0, -120.0]))


def probe(seed: int, variation=None, noise=NOISY) -> SyntheticProbe:
    rng = np.random.default_rng(seed)
    return SyntheticProbe(
        random_truth(rng), noise, rng=rng, reference=SITE, alpha0_deg=7.0, variation=variation
    )


def z_scores(res, truth) -> np.ndarray:
    p = res.magnetometer
    return np.asarray(np.abs(p.params.vector() - truth.mag.params.vector()) / p.sigma)


@settings(max_examples=8, deadline=None)
@given(st.integers(0, 10_000))
def test_a_zero_variation_is_the_constant_field_fit(seed):
    r = probe(seed).readings(standard_36(), 10)
    told = fit(replace(r, field_variation_nt=np.zeros((len(r), 3))), SITE)
    plain = fit(r, SITE)
    np.testing.assert_allclose(
        told.magnetometer.params.vector(), plain.magnetometer.params.vector(), rtol=0, atol=1e-9
    )
    np.testing.assert_allclose(told.magnetometer.sigma, plain.magnetometer.sigma, rtol=1e-9)
    assert abs(told.alpha0 - plain.alpha0) < 1e-12 and abs(told.dip - plain.dip) < 1e-12
    assert told.field_model is not None and told.field_model.source == "reference"
    assert plain.field_model is None


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_a_told_variation_recovers_the_truth_the_blind_fit_misses(seed):
    p = probe(seed, ramp)
    r = p.readings(standard_36(), 50, tell_variation=True)
    told = fit(r, SITE)
    z = z_scores(told, p.truth)
    assert np.count_nonzero(z <= 2.0) >= 10 and z.max() < 3.5, z
    assert abs(np.degrees(told.alpha0) - 7.0) < 2.0 * np.degrees(told.bench["alpha0"].sigma) + 1e-3
    blind = fit(replace(r, field_variation_nt=None), SITE)
    assert z_scores(blind, p.truth).max() > 5.0


def test_told_variation_enters_the_expected_field_of_each_reading():
    # Noise-free: the told fit's residuals are at rounding level, the blind fit's are not.
    p = probe(8, ramp, Noise(0.0, 0.0))
    r = p.readings(standard_36(), 5, tell_variation=True)
    told = fit(r, SITE)
    assert told.magnetometer.residuals.max_abs < 1e-3
    assert fit(replace(r, field_variation_nt=None), SITE).magnetometer.residuals.max_abs > 1.0


def test_the_variation_is_what_the_synthetic_probe_adds_to_the_site_field():
    v = np.array([30.0, -20.0, 45.0])
    p = probe(9, lambda t: np.tile(v, (np.size(t), 1)), Noise(0.0, 0.0))
    mag, _, _ = p.sample(30.0, 60.0, 200.0, t=3.0)
    C = dcm(np.radians(37.0), np.radians(60.0), np.radians(200.0))
    K, o = p.truth.mag.matrix, p.truth.mag.offset
    np.testing.assert_allclose(mag, K @ C @ (SITE.field_vector() + v) + o, atol=1e-8)
    many, _, _ = p.sample_many([30.0], [60.0], [200.0], [3.0])
    np.testing.assert_allclose(many[0], mag, atol=1e-8)


def thermal_readings(seed: int, temps, per: int = 5) -> tuple[Readings, np.ndarray]:
    rng = np.random.default_rng(seed)
    p = SyntheticProbe(random_thermal_truth(rng), Noise(10.0, 0.002), rng=rng, reference=SITE)
    r = concatenate([p.readings(standard_36(), per, temp_c=t) for t in temps])
    return r, np.repeat(np.arange(len(temps)), 36 * per)


def test_total_field_per_plateau_is_refused_with_a_thermal_sensitivity():
    # Two plateaus, K linear in temperature: K at the second plateau absorbs any scale of
    # its field exactly.
    r, plateau = thermal_readings(11, (25.0, 150.0))
    with pytest.raises(NotIdentifiableError) as exc:
        fit(r, SITE, degrees="1,1,1", field_blocks=plateau)
    msg = str(exc.value)
    assert "cannot tell apart" in msg and "total field of field block" in msg
    assert "sensitivity" in msg and "float only the dip" in msg
    assert "\n" not in msg
    # The dip alone per plateau is identifiable.
    res = fit(r, SITE, degrees="1,1,1", field_blocks=plateau, block_quantities="dip")
    assert res.field_model is not None and len(res.field_model.blocks) == 2
    assert res.field_model.floated == ("dip",)
    for b in res.field_model.blocks:
        assert abs(np.degrees(b.dip.value) - 65.0) < 0.05


def test_floated_blocks_recover_field_steps():
    steps = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, -60.0], [40.0, 0.0, 80.0]])
    edges = np.array([120.0, 240.0])  # the 6-minute run in three blocks

    def var(t):
        return steps[np.searchsorted(edges, t, side="right")]

    p = probe(12, var)
    r = p.readings(standard_36(), 50, tell_variation=True)
    labels = np.searchsorted(edges, np.arange(len(r)) // 50 * 10.0, side="right")
    res = fit(replace(r, field_variation_nt=None), SITE, field_blocks=labels)
    assert res.field_model is not None and res.field_model.source == "site"
    blocks = res.field_model.blocks
    assert [b.label for b in blocks] == [0, 1, 2]
    for b, s in zip(blocks[1:], steps[1:], strict=True):
        f = SITE.field_vector() + s
        want_t = float(np.linalg.norm(f))
        want_dip = float(np.arctan2(f[2], f[0]))
        assert abs(b.total_field.value - want_t) < 4 * b.total_field.sigma + 0.5
        assert abs(b.dip.value - want_dip) < 4 * b.dip.sigma + 1e-6
    assert z_scores(res, p.truth).max() < 4.0
    # The result says so in JSON, and reads back.
    back = CalibrationResult.from_json(res.to_json())
    assert back.field_model is not None
    assert back.field_model.floated == ("total_field", "dip")
    for a, b in zip(back.field_model.blocks, blocks, strict=True):
        assert (a.label, a.n_readings) == (b.label, b.n_readings)
        assert abs(a.total_field.value - b.total_field.value) < 1e-9
        assert abs(a.dip.value - b.dip.value) < 1e-12


def test_a_result_without_field_loads_as_the_site_field():
    r = probe(13).readings(standard_36(), 3)
    d = fit(r, SITE).to_dict()
    assert "field" not in d
    assert CalibrationResult.from_dict(d).field_model is None


def test_hostile_field_inputs_are_one_line():
    r = probe(14).readings(standard_36(), 2)
    with pytest.raises(CalibrationInputError, match="field_variation_nt has shape"):
        replace(r, field_variation_nt=np.zeros((3, 3)))
    with pytest.raises(CalibrationInputError, match="beyond"):
        replace(r, field_variation_nt=np.full((len(r), 3), 5.0e4))
    with pytest.raises(CalibrationInputError, match="non-finite"):
        replace(r, field_variation_nt=np.full((len(r), 3), np.nan))
    with pytest.raises(CalibrationInputError, match="labels, expected one per reading"):
        fit(r, SITE, field_blocks=[0, 1])
    with pytest.raises(CalibrationInputError, match="unknown 'declination'"):
        fit(r, SITE, field_blocks=np.arange(len(r)) % 2, block_quantities="declination")


@settings(max_examples=6, deadline=None)
@given(
    st.integers(0, 10_000),
    st.lists(st.floats(-300.0, 300.0), min_size=3, max_size=3),
    st.lists(st.floats(-100.0, 100.0), min_size=3, max_size=3),
)
def test_any_told_variation_noise_free_gives_the_truth(seed, slope, step):
    slope_v, step_v = np.array(slope), np.array(step)

    def var(t):
        t = np.asarray(t, float)[:, None]
        return t / 360.0 * slope_v + (t > 180.0) * step_v

    p = probe(seed, var, Noise(0.0, 0.0))
    res = fit(p.readings(standard_36(), 2, tell_variation=True), SITE)
    err = res.magnetometer.params.vector() - p.truth.mag.params.vector()
    assert np.abs(err[:9]).max() < 1e-7 and np.abs(err[9:]).max() < 1e-3
    assert abs(np.degrees(res.alpha0) - 7.0) < 1e-6 and abs(np.degrees(res.dip) - 65.0) < 1e-6
