"""Verification of a thermal calibration: every reading corrected at its own temperature,
an attitude verified once per temperature plateau (never averaged across plateaus)."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.designs import heldout_36, standard_36
from calibration.fit import fit
from calibration.readings import concatenate
from calibration.reference import FieldReference
from calibration.synthetic import Noise, SyntheticProbe, random_thermal_truth
from calibration.verify import verify

TRUE = FieldReference(50_000.0, 65.0)
FIT_C = (25.0, 60.0, 110.0, 150.0)
HELD_C = (85.0, 130.0)


def _thermal(seed: int):
    rng = np.random.default_rng(seed)
    truth = random_thermal_truth(rng)
    probe = SyntheticProbe(truth, Noise(10.0, 0.002, 0.05), rng=rng, reference=TRUE,
                           alpha0_deg=2.0)
    fit_r = concatenate([probe.readings(standard_36(), 6, temp_c=t) for t in FIT_C])
    # the same held-out attitudes (same attitude ids) at two temperatures
    held = concatenate([probe.readings(heldout_36(), 10, temp_c=t) for t in HELD_C])
    return probe, fit(fit_r, TRUE), held


def test_each_attitude_is_verified_per_plateau_at_its_own_temperature():
    probe, res, held = _thermal(4)
    assert res.temperature is not None and not res.temperature.constant
    v = verify(held, res)
    # 36 attitudes at 2 plateaus: 72 rows, each of one plateau's readings
    assert v.attitude_id.size == 72
    assert v.plateau is not None and v.temp_c is not None
    assert sorted(np.unique(v.plateau).tolist()) == [0, 1]
    for k, t in enumerate(HELD_C):
        rows = v.plateau == k
        assert rows.sum() == 36
        np.testing.assert_allclose(v.temp_c[rows], t, atol=0.1)
    assert (v.n_readings == 10).all()
    # corrected at its own temperature, the held-out azimuth is at the noise level
    # (10 nT on ~20000 nT horizontal: a few hundredths of a degree per reading)
    s = v.summary()["after"]["azimuth"]
    assert s["rms"] < 0.03
    assert s["max_abs"] < 0.1
    # the model residual per row is noise too (a T_ref model would leave hundreds of nT)
    assert np.abs(v.mag_residual).max() < 15.0
    rows = v.to_dict()["attitudes"]
    assert {r["plateau"] for r in rows} == {0, 1}


def test_given_plateau_labels_are_the_rows_grouping():
    _, res, held = _thermal(5)
    lab = np.where(held.temp_c > 100.0, 7, 3)
    v = verify(held, res, plateau=lab)
    assert sorted(np.unique(v.plateau).tolist()) == [3, 7]
    sub = v.select(v.plateau == 7)
    assert sub.attitude_id.size == 36
    r = held.subset(v.reading_mask(v.plateau == 7))
    assert len(r) == 360 and np.all(r.temp_c > 100.0)
    assert sub.group is not None and sub.group.size == len(r)
    # the selected rows are the same numbers as in the whole verification
    np.testing.assert_allclose(sub.after.azimuth, v.after.azimuth[v.plateau == 7])


def test_a_room_temperature_result_is_not_pooled_across_plateaus():
    probe, res, held = _thermal(6)
    room = fit(concatenate([probe.readings(standard_36(), 6, temp_c=25.0)]), TRUE)
    assert room.temperature is None or room.temperature.constant
    v = verify(held, room)
    assert v.attitude_id.size == 72  # still one row per (attitude, plateau)
    # the room-temperature calibration is far off at 130 deg C, the thermal one is not
    hot = v.plateau == 1
    assert np.nanmax(np.abs(v.after.total_field[hot])) > 50.0
    good = verify(held, res)
    assert np.nanmax(np.abs(good.after.total_field[good.plateau == 1])) < 15.0


def test_acceptance_scatter_follows_the_rows_of_verify():
    from calibration import acceptance

    _, res, held = _thermal(7)
    v = verify(held, res)
    sc = acceptance.scatter(v, held)
    assert len(sc) == v.attitude_id.size
    # type A of a mean of 10 readings: the per-reading azimuth scatter / sqrt(10)
    az = np.array([s["azimuth"] for s in sc], dtype=float)
    assert np.all(az > 0) and np.nanmedian(az) == pytest.approx(
        np.nanstd(v.after_readings.azimuth) / np.sqrt(10), rel=0.5)
