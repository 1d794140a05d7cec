"""Identifiability is judged whatever the units of a parameter: a coefficient per deg C^3
over 25-150 deg C has a column a million million times an offset's, and that alone must
not make the offset look like a parameter no reading sees."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.azimuth import azimuth, zenith_toolface
from calibration.correct import correct
from calibration.designs import heldout_36, standard_36
from calibration.errors import NotIdentifiableError
from calibration.fit import fit, unidentified
from calibration.readings import concatenate
from calibration.reference import FieldReference
from calibration.synthetic import (
    Noise,
    ProbeTruth,
    SyntheticProbe,
    TriadTruth,
    random_thermal_truth,
)
from calibration.thermal import Degrees, Term

TRUE = FieldReference(50_000.0, 65.0)
ALPHA0_DEG = 2.0
PLATEAUS_C = (25.0, 50.0, 75.0, 100.0, 125.0, 150.0)  # six: enough for degree 3 (and 4, 5)
HELD_C = (40.0, 90.0, 140.0)  # between the plateaus: never fitted


def wrapped_deg(x):
    return (np.asarray(x) + 180.0) % 360.0 - 180.0


def cubic_truth(rng):
    """A typical thermal probe whose magnetometer offsets also have a cubic term: 1e-4 to
    2e-4 nT/deg C^3, 200 to 400 nT at 150 deg C (the noise is 10 nT)."""
    base = random_thermal_truth(rng)
    cubic = rng.uniform(1e-4, 2e-4, 3) * rng.choice([-1.0, 1.0], 3)
    coef = dict(base.mag.temperature)
    for k, ax in enumerate("xyz"):
        coef[f"offset_{ax}"] = np.append(coef[f"offset_{ax}"], cubic[k])
    mag = TriadTruth(base.mag.matrix, base.mag.offset, coef, base.mag.t_ref_c)
    return ProbeTruth(mag, base.acc), cubic


def floor_azimuth_deg(truth, held, temp_c):
    """The noise floor: the held-out readings corrected with the true parameters at the
    probe's true temperature, against the true bench zero."""
    n = len(held)
    Km, om = truth.mag.at(np.full(n, temp_c))
    Ka, oa = truth.acc.at(np.full(n, temp_c))
    m = np.linalg.solve(Km, (held.mag - om)[:, :, None])[:, :, 0]
    a = np.linalg.solve(Ka, (held.acc - oa)[:, :, None])[:, :, 0]
    zt, tt = zenith_toolface(a)
    return wrapped_deg(np.degrees(azimuth(m, zt, tt)) - np.degrees(held.alpha) - ALPHA0_DEG)


def held_out_azimuth_rms_deg(res, probe, truth):
    """RMS azimuth error of ``res`` and of the noise floor at held-out attitudes and
    temperatures (tilted attitudes: a vertical one has no azimuth)."""
    fitted, floor = [], []
    for t in HELD_C:
        held = probe.readings(heldout_36(), 3, temp_c=t)
        out = correct(res, held)
        tilted = (np.degrees(held.theta) > 10.0) & (np.degrees(held.theta) < 170.0)
        fitted.append(wrapped_deg(np.degrees(out.azimuth - held.alpha - res.alpha0))[tilted])
        floor.append(floor_azimuth_deg(truth, held, t)[tilted])
    rms = float(np.sqrt(np.mean(np.concatenate(fitted) ** 2)))
    return rms, float(np.sqrt(np.mean(np.concatenate(floor) ** 2)))


def test_a_degree_3_thermal_fit_over_25_to_150_reaches_the_noise_floor():
    rng = np.random.default_rng(31)
    truth, cubic = cubic_truth(rng)
    probe = SyntheticProbe(truth, Noise(10.0, 0.002, 0.05), rng=rng, reference=TRUE,
                           alpha0_deg=ALPHA0_DEG)
    r = concatenate([probe.readings(standard_36(), 3, temp_c=t) for t in PLATEAUS_C])
    res = fit(r, FieldReference(50_000.0, 65.2), degrees="3,3,3")
    tm = res.temperature
    assert tm is not None
    th = tm.triads["magnetometer"]
    assert th.degrees == Degrees(3, 3, 3)
    # The cubic drift of each offset is found, in nT per deg C^3 as stored, within 4 sigma
    # (the truth is 15 to 25 sigma from zero: a fit without it would fail here).
    for k in range(3):
        m = th.terms.index(Term(k, 3, 3))
        assert abs(th.coefficients[m] - cubic[k]) < 4.0 * th.sigma[m], (k, cubic[k])
    # Held-out attitudes at held-out temperatures: about the noise floor.
    rms, rms_floor = held_out_azimuth_rms_deg(res, probe, truth)
    print(f"degree 3: held-out azimuth RMS {rms:.5f} deg, noise floor {rms_floor:.5f} deg, "
          f"ratio {rms / rms_floor:.3f}")
    assert rms < 1.1 * rms_floor, (rms, rms_floor)


def test_a_field_component_no_attitude_sees_is_still_named_at_degree_3():
    # Dip 0 and the bench zero 90 deg from north: with alpha 0/180 the field lies along the
    # turntable's tilt axis at every attitude and never gets a Z3 component, so no reading
    # sees the magnetometer's z column of K at any power of dT (test_fit's equatorial case,
    # with a temperature model).
    field = FieldReference(TRUE.total_nt, 0.0)
    rng = np.random.default_rng(10)
    probe = SyntheticProbe(random_thermal_truth(rng), Noise(0.0, 0.0), rng=rng,
                           reference=field, alpha0_deg=90.0)
    r = concatenate([probe.readings(standard_36(), 2, temp_c=t) for t in PLATEAUS_C])
    with pytest.raises(NotIdentifiableError) as info:
        fit(r, field, degrees="3,3,3")
    names = set(info.value.parameters)
    z_column = {
        f"magnetometer {kind}{'' if k == 0 else f' dT^{k}'}"
        for kind in ("sensitivity z", "misalignment xz", "misalignment yz")
        for k in range(4)
    }
    assert names == z_column, sorted(names)
    assert "more azimuths" in str(info.value) and "\n" not in str(info.value)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.lists(st.floats(-12.0, 12.0), min_size=6, max_size=6),
    st.integers(0, 5),
)
def test_the_verdict_does_not_depend_on_the_units_of_a_parameter(seed, log_units, dead):
    # A coefficient in other units (per deg C^k instead of per (100 deg C)^k, nT instead
    # of pT) multiplies its column; with the column's scale given, nothing else changes.
    rng = np.random.default_rng(seed)
    J = rng.standard_normal((40, 6))
    J[:, dead] *= 1e-17  # rounding level: a parameter no reading sees
    names = [f"p{k}" for k in range(6)]
    units = 10.0 ** np.asarray(log_units)
    base, cond = unidentified(J, names)
    assert base == [names[dead]]
    got, cond_u = unidentified(J * units, names, units)
    assert got == base
    assert cond_u == pytest.approx(cond, rel=1e-6)


def test_a_degree_3_fit_floating_the_dip_per_plateau_is_not_refused():
    # The field blocks' own check (calibration.field_variation) judges the triad's columns
    # as the fit does: the offsets are seen at degree 3 too.
    rng = np.random.default_rng(11)
    probe = SyntheticProbe(random_thermal_truth(rng), Noise(10.0, 0.002), rng=rng,
                           reference=TRUE)
    r = concatenate([probe.readings(standard_36(), 2, temp_c=t) for t in PLATEAUS_C])
    plateau = np.repeat(np.arange(len(PLATEAUS_C)), 36 * 2)
    res = fit(r, TRUE, degrees="3,3,3", field_blocks=plateau, block_quantities="dip")
    assert res.field_model is not None and len(res.field_model.blocks) == len(PLATEAUS_C)
    for b in res.field_model.blocks:
        assert abs(np.degrees(b.dip.value) - 65.0) < 0.05
