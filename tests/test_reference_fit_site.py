"""calibration.field_variation.in_site_field: held-out readings taken in a varying field,
put back in the site field with the fitted calibration, read as the probe would have."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from calibration.designs import heldout_36, standard_36
from calibration.field_variation import in_site_field
from calibration.fit import fit
from calibration.reference import FieldReference
from calibration.synthetic import Noise, SyntheticProbe, random_truth


def _probe(truth, ref, variation=None):
    return SyntheticProbe(truth, Noise(0.0, 0.0, 0.0), rng=np.random.default_rng(0),
                          reference=ref, alpha0_deg=4.0, variation=variation)


def test_readings_in_a_storm_are_put_back_in_the_site_field():
    rng = np.random.default_rng(11)
    truth = random_truth(rng)
    ref = FieldReference(50_000.0, 65.0)
    storm = np.array([-150.0, 60.0, 20.0])

    def var(t):
        return np.asarray(t, float)[:, None] / 600.0 * storm

    fitted = _probe(truth, ref, var).readings(standard_36(), 4, tell_variation=True)
    res = fit(fitted, ref)
    held = _probe(truth, ref, var).readings(heldout_36(), 2, t0_s=300.0,
                                            tell_variation=True)
    quiet = _probe(truth, ref).readings(heldout_36(), 2, t0_s=300.0)
    back = in_site_field(held, res)
    assert back.field_variation_nt is None
    assert np.abs(held.mag - quiet.mag).max() > 50.0  # the storm is in the raw readings
    assert np.abs(back.mag - quiet.mag).max() < 0.05  # nT: the fit's K and alpha0
    assert in_site_field(quiet, res) is quiet  # nothing told, nothing changed
    assert np.array_equal(replace(back, mag=held.mag).acc, held.acc)
