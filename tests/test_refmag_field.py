"""The field-variation model's magnitudes on a hand-moved clock (no timing involved):
quiet-day range, slow noise, a storm, a step (DOMAIN.md "The field is not constant")."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.sim.field_variation import HOUR_S, FieldVariation, Step, Storm


def _series(model: FieldVariation, t0: float, t1: float, dt: float) -> np.ndarray:
    return np.array([model.variation_ned(t) for t in np.arange(t0, t1, dt)])


def test_a_quiet_day_varies_by_tens_of_nt_mostly_in_daytime():
    model = FieldVariation(start_hour=0.0)          # world t = 0 at local midnight
    day = _series(model, 0.0, 24 * HOUR_S, 60.0)
    north_range = np.ptp(day[:, 0])
    assert 20.0 < north_range < 60.0
    assert np.max(np.hypot(day[:, 0], day[:, 1])) < 50.0   # "about +-50 nT at most"
    assert 5.0 < np.ptp(day[:, 1]) < 40.0
    night = day[:4 * 60]                              # 00:00 .. 04:00
    assert np.ptp(night[:, 0]) < 10.0
    noon = model.variation_ned(12 * HOUR_S)
    assert noon[0] < -20.0                            # north dips towards noon


def test_the_slow_noise_has_the_rms_asked_for_and_depends_on_the_seed():
    model = FieldVariation(sq_north_nt=0.0, sq_east_nt=0.0, sq_down_nt=0.0, noise_rms_nt=2.0)
    days = _series(model, 0.0, 20 * 24 * HOUR_S, 60.0)
    assert np.std(days, axis=0) == pytest.approx([2.0, 2.0, 2.0], rel=0.3)
    other = FieldVariation(sq_north_nt=0.0, sq_east_nt=0.0, sq_down_nt=0.0,
                           noise_rms_nt=2.0, seed=1)
    assert not np.allclose(model.variation_ned(1234.0), other.variation_ned(1234.0))
    # a pure function of t: the same t gives the same field, whatever came before
    assert np.array_equal(model.variation_ned(1234.0), model.variation_ned(1234.0))
    # slow: over one second it hardly moves
    step = np.abs(np.diff(_series(model, 0.0, 3600.0, 1.0), axis=0)).max()
    assert step < 0.2


def test_a_storm_moves_the_field_by_hundreds_of_nt_over_an_hour():
    quiet = FieldVariation(noise_rms_nt=0.0)
    stormy = FieldVariation(noise_rms_nt=0.0, storms=(Storm(start_s=1000.0),))
    t = np.arange(0.0, 1000.0 + 3 * HOUR_S, 1.0)
    d = np.array([stormy.variation_ned(x) - quiet.variation_ned(x) for x in t])
    assert np.abs(d[t < 1000.0]).max() == 0.0          # nothing before it starts
    at_hour = d[t == 1000.0 + HOUR_S][0]
    assert 200.0 < -at_hour[0] < 400.0                 # north down by hundreds of nT
    rate = np.abs(np.diff(d, axis=0)).max()            # nT per second
    assert 0.5 < rate < 10.0                           # "several nT/s at worst"
    assert np.abs(d[-1]).max() < 0.5 * np.abs(at_hour).max()   # recovering after


def test_a_step_shifts_the_field_for_its_duration_only():
    step = Step(start_s=100.0, duration_s=30.0, delta_ned=(25.0, -10.0, 40.0))
    base = FieldVariation()
    model = FieldVariation(steps=(step,))
    for t, want in ((99.9, (0, 0, 0)), (100.0, step.delta_ned), (129.9, step.delta_ned),
                    (130.0, (0, 0, 0))):
        assert np.allclose(model.variation_ned(t) - base.variation_ned(t), want, atol=1e-9)
