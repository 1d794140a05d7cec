"""The temperature channel's lag: simulated (synthetic probe), inverted and estimated by
the fit on readings taken while the temperature ramps."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.azimuth import wrap_pi
from calibration.correct import correct
from calibration.designs import heldout_36, standard_36
from calibration.errors import CalibrationInputError
from calibration.fit import fit
from calibration.readings import Readings
from calibration.reference import FieldReference
from calibration.result import CalibrationResult
from calibration.synthetic import Noise, SyntheticProbe, random_thermal_truth
from calibration.thermal_lag import (
    ChannelLag,
    channel_slope,
    fit_with_lag,
    lagged,
    score_variance,
    sensor_temperature,
)

FIELD = FieldReference(50_000.0, 65.0)
NOISE = Noise(10.0, 0.002, 0.05)
PER_VISIT = 2
VISIT_S = 4.0  # a move and a settle, then two readings 0.1 s apart
RATE_C_PER_MIN = 5.0
MAX_LAG_S = 600.0


def ramp_times(rate_c_per_min: float, top_c: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    """(times s, sensors' true temperature deg C): 25 -> top -> 25 at the rate, the
    sensors following the setpoint with a 300 s core lag."""
    half = (top_c - 25.0) / rate_c_per_min * 60.0
    visits = int(2 * half / VISIT_S)
    t = (np.repeat(np.arange(visits) * VISIT_S, PER_VISIT)
         + np.tile(np.arange(PER_VISIT) * 0.1, visits))
    sp = np.interp(t, [0.0, half, 2 * half], [25.0, top_c, 25.0])
    return t, lagged(t, sp, 300.0)


def ramp_readings(probe: SyntheticProbe, rate_c_per_min: float) -> tuple[Readings, np.ndarray]:
    t, true_c = ramp_times(rate_c_per_min)
    design = standard_36()
    visits = t.size // PER_VISIT
    att = design[np.arange(visits) % design.shape[0]].repeat(PER_VISIT, axis=0)
    mag, acc, temp = probe.sample_many(att[:, 0], att[:, 1], att[:, 2], t, true_c)
    ids = np.repeat(np.arange(visits), PER_VISIT)
    return Readings.from_degrees(att[:, 0], att[:, 1], att[:, 2], mag, acc, temp,
                                 attitude_id=ids), t


def probe(seed: int, lag_s: float) -> SyntheticProbe:
    rng = np.random.default_rng(seed)
    return SyntheticProbe(random_thermal_truth(rng), NOISE, rng=rng, reference=FIELD,
                          channel_lag_s=lag_s)


def test_without_lag_the_probe_is_what_it_was() -> None:
    """The default path (no lag argument: main's code) and an explicit zero lag give the
    same bits; a lag changes the reported temperature only, never the sensors."""
    truth = random_thermal_truth(np.random.default_rng(3))
    design = standard_36()
    temp = np.linspace(25.0, 90.0, 36 * 4)

    def run(**kw: float) -> Readings:
        p = SyntheticProbe(truth, NOISE, rng=np.random.default_rng(11), reference=FIELD, **kw)
        return p.readings(design, 4, temp_c=temp)

    old, zero, lag = run(), run(channel_lag_s=0.0), run(channel_lag_s=120.0)
    for name in ("mag", "acc", "temp_c", "alpha", "theta", "phi"):
        assert np.array_equal(getattr(old, name), getattr(zero, name)), name
    assert np.array_equal(old.mag, lag.mag) and np.array_equal(old.acc, lag.acc)
    assert lag.temp_c is not None and old.temp_c is not None
    assert np.max(np.abs(lag.temp_c - old.temp_c)) > 1.0
    one = SyntheticProbe(truth, NOISE, rng=np.random.default_rng(5), reference=FIELD)
    zero1 = SyntheticProbe(truth, NOISE, rng=np.random.default_rng(5), reference=FIELD,
                           channel_lag_s=0.0)
    for k in range(5):
        a, b = one.sample(0.0, 30.0, 60.0, t=k, temp_c=30.0 + k), zero1.sample(
            0.0, 30.0, 60.0, t=k, temp_c=30.0 + k)
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@settings(max_examples=25, deadline=None)
@given(tau=st.floats(10.0, 900.0), rate=st.floats(0.2, 3.0))
def test_a_channel_on_a_ramp_trails_by_rate_times_lag(tau: float, rate: float) -> None:
    t = np.arange(0.0, 20 * tau, 1.0)
    true_c = 25.0 + rate / 60.0 * t
    ch = lagged(t, true_c, tau)
    late = t > 10 * tau  # long after the start the lag is steady
    assert np.allclose(true_c[late] - ch[late], rate / 60.0 * tau, rtol=1e-3)
    back = sensor_temperature(t, ch, tau)
    assert np.max(np.abs(back[late] - true_c[late])) < 1e-3  # deg C: far below any noise


def test_the_synthetic_sample_path_lags_as_the_batch_path() -> None:
    rng = np.random.default_rng(2)
    p = SyntheticProbe(random_thermal_truth(rng), Noise(10.0, 0.002, 0.0), rng=rng,
                       channel_lag_s=200.0)
    t, true_c = ramp_times(2.0)
    _, _, batch = p.sample_many(0.0, 30.0, 0.0, t, true_c)
    single = np.array([p.sample(0.0, 30.0, 0.0, t=float(a), temp_c=float(c))[2]
                       for a, c in zip(t, true_c, strict=True)])
    assert np.max(np.abs(batch - single)) < 1e-9
    assert np.max(np.abs(batch - true_c)) > 1.0


def test_the_slope_ignores_the_channels_noise() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 3600.0, 0.5)
    temp = 25.0 + 0.03 * t + rng.normal(0.0, 0.05, t.size)
    s = channel_slope(t, temp, 60.0)
    inner = (t > 60) & (t < 3540)
    assert np.max(np.abs(s[inner] - 0.03)) < 0.002


@settings(max_examples=2, deadline=None)
@given(tau=st.floats(60.0, 300.0), seed=st.integers(0, 10_000))
def test_the_fit_recovers_the_lag_within_its_uncertainty(tau: float, seed: int) -> None:
    r, t = ramp_readings(probe(seed, tau), RATE_C_PER_MIN)
    res, search = fit_with_lag(r, t, fit, FIELD, degrees="2,2,1", max_lag_s=MAX_LAG_S,
                               diagnose=False)
    assert res.temperature is not None and res.temperature.channel_lag is not None
    lag = res.temperature.channel_lag
    assert 0 < lag.u1_s < 30.0
    assert abs(lag.tau_s - tau) <= 4.0 * lag.u1_s + 2.0  # + the search's 2 s tolerance
    assert len(search.tau_s) == len(search.deviance) >= 5


def test_modelling_the_lag_beats_ignoring_it() -> None:
    """Azimuth error on soaked held-out readings at 60 deg C: lower with the lag fitted."""
    p = probe(7, 200.0)
    r, t = ramp_readings(p, RATE_C_PER_MIN)
    held = p.readings(heldout_36(), 5, temp_c=60.0)
    aware, _ = fit_with_lag(r, t, fit, FIELD, degrees="2,2,1", max_lag_s=MAX_LAG_S)
    blind, _ = fit_with_lag(r, t, fit, FIELD, degrees="2,2,1", tau_s=0.0)

    def rms(res: CalibrationResult) -> float:
        e = wrap_pi(correct(res, held).azimuth - (held.alpha + res.alpha0))
        return float(np.degrees(np.sqrt(np.mean(e**2))))

    assert rms(aware) < 0.8 * rms(blind)
    assert blind.temperature is not None and blind.temperature.channel_lag is not None
    assert blind.temperature.channel_lag.tau_s == 0.0


def test_the_result_records_the_lag_and_old_results_load() -> None:
    p = probe(4, 150.0)
    r, t = ramp_readings(p, RATE_C_PER_MIN)
    res, _ = fit_with_lag(r, t, fit, FIELD, degrees="1,1,0", tau_s=150.0)
    text = res.to_json()
    back = CalibrationResult.from_json(text)
    assert back.temperature is not None and back.temperature.channel_lag == ChannelLag(150.0)
    d = json.loads(text)
    del d["temperature"]["channel_lag"]
    old = CalibrationResult.from_json(json.dumps(d))
    assert old.temperature is not None and old.temperature.channel_lag is None
    d["temperature"]["channel_lag"] = {"tau_s": "slow"}
    with pytest.raises(CalibrationInputError, match="channel_lag"):
        CalibrationResult.from_json(json.dumps(d))


def test_hostile_lag_inputs_are_one_line_errors() -> None:
    truth = random_thermal_truth(np.random.default_rng(0))
    with pytest.raises(CalibrationInputError, match="channel_lag_s"):
        SyntheticProbe(truth, channel_lag_s=-1.0)
    with pytest.raises(CalibrationInputError, match="time order"):
        lagged([0.0, 2.0, 1.0], [25.0, 26.0, 27.0], 10.0)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_independent_scores_have_the_variance_of_their_sum(seed: int) -> None:
    """White scores: the window's variance of their sum is sum(g^2) (what the curvature
    alone states), within the estimate's own scatter."""
    rng = np.random.default_rng(seed)
    t = np.arange(5000) * 1.0
    g = rng.normal(0.0, 1.0, t.size)
    ratio = score_variance(t, g, 20.0) / float(np.sum((g - g.mean()) ** 2))
    assert 0.7 < ratio < 1.3, ratio


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_scores_shared_by_neighbours_add_up(seed: int) -> None:
    """Scores common to the 10 readings of each 10 s block (as a slope estimate's error
    is): the sum's variance is 10 times sum(g^2), and the window sees it."""
    rng = np.random.default_rng(seed)
    # 5000 blocks: the window's estimate then scatters by about 5 % (2000 seeds: mean
    # 9.65, sd 0.48, 8.0-11.2), so the bounds sit 7 sigma out; with 500 blocks (sd 1.5)
    # one seed in 50 fell outside them
    t = np.arange(50000) * 1.0
    g = np.repeat(rng.normal(0.0, 1.0, 5000), 10)
    ratio = score_variance(t, g, 100.0) / float(np.sum((g - g.mean()) ** 2))
    assert 6.0 < ratio < 14.0, ratio
    # taken twice as densely (each score now twice, 20 to a block), the sum doubles and
    # its variance is four times: what counts is the readings' time, not their number
    t2 = np.arange(100000) * 0.5
    dense = score_variance(t2, np.repeat(g, 2), 100.0)
    assert dense == pytest.approx(4.0 * score_variance(t, g, 100.0), rel=0.1)


def test_the_uncertainty_grows_where_residuals_are_correlated() -> None:
    """A slow field disturbance the fit does not model (20 nT, a 15 min period: the
    geomagnetic field's motion without a reference magnetometer) makes the residuals
    correlated over minutes: the curvature alone then states too small a U; the stated U
    holds the truth. On the same ramp without it the two agree (the readings' scores
    carry the deviance's own information)."""
    rng = np.random.default_rng(1)
    tau = float(rng.uniform(60.0, 300.0))
    r, t = ramp_readings(probe(1, tau), RATE_C_PER_MIN)
    phase = rng.uniform(0.0, 2 * np.pi, 3)
    moved = replace(r, mag=r.mag + 20.0 * np.sin(2 * np.pi * t[:, None] / 900.0 + phase))
    for readings, correlated in ((moved, True), (r, False)):
        res, search = fit_with_lag(readings, t, fit, FIELD, degrees="2,2,1",
                                   max_lag_s=MAX_LAG_S, diagnose=False)
        assert res.temperature is not None and res.temperature.channel_lag is not None
        lag = res.temperature.channel_lag
        assert abs(lag.tau_s - tau) <= 2.0 * lag.u1_s, (lag, tau)
        assert lag.u1_s >= search.curvature_u1_s > 0
        if correlated:
            assert lag.u1_s > 2.0 * search.curvature_u1_s, (lag, search.curvature_u1_s)
        else:
            assert lag.u1_s < 1.6 * search.curvature_u1_s, (lag, search.curvature_u1_s)
