"""`[model] lag` of a procedure file and the parameters of calibration.thermal_lag.
fit_with_lag: what is accepted, and the one line that refuses anything else (issue 13)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rampfit_sessions import procedure_text

from calibration.errors import CalibrationInputError
from calibration.fit import fit
from calibration.readings import Readings
from calibration.reference import FieldReference
from calibration.synthetic import Noise, SyntheticProbe, random_thermal_truth
from calibration.thermal_lag import MAX_LAG_S, ChannelLag, fit_with_lag, sensor_temperature
from procedures.analysis import at_sensor_temperature
from procedures.errors import ProceduresInputError
from procedures.procedure import parse_procedure

ROOM = """\
[procedure]
name = "room"

[[attitudes]]
alpha = 0
theta = 90
phi = 0

[model]
lag = "estimate"
"""


@pytest.mark.parametrize(("value", "lag_s"), [
    ('"estimate"', None), ('"ignore"', 0.0), ("0", 0.0), ("120", 120.0),
    ("45.5", 45.5), (f"{MAX_LAG_S:g}", MAX_LAG_S), ('" Estimate "', None)])
def test_model_lag_is_parsed_into_the_model_spec(value, lag_s):
    p = parse_procedure(procedure_text(value), "ramp.toml")
    assert p.model.lag_s == lag_s


def test_a_plateau_procedure_ignores_the_lag_unless_it_says_so():
    # soaked plateaus do not see the lag: every procedure written before it fits as before
    assert parse_procedure(procedure_text(""), "p.toml").model.lag_s == 0.0


def _line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


@pytest.mark.parametrize(("value", "says"), [
    ('"soon"', "expected \"estimate\", \"ignore\" or a lag in seconds, got 'soon'"),
    ("-1", "from 0 to 1800, got -1"),
    ("1801", "from 0 to 1800, got 1801"),
    ("nan", "expected a finite number, got nan"),
    ("inf", "expected a finite number, got inf"),
    ("true", "got True"),
    ("[60]", "got [60]"),
])
def test_a_bad_lag_is_refused_naming_the_file_and_line(value, says):
    text = procedure_text('"estimate"').replace('lag = "estimate"', f"lag = {value}")
    with pytest.raises(ProceduresInputError) as exc:
        parse_procedure(text, "ramp.toml")
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"ramp.toml:{_line_of(text, 'lag =')}: model.lag: "), msg
    assert says in msg, msg


def test_a_lag_at_room_temperature_is_refused():
    with pytest.raises(ProceduresInputError, match=r"room.toml:10: model.lag: a channel lag "
                       r"needs readings at temperatures"):
        parse_procedure(ROOM, "room.toml")


def _ramp(n: int = 240, seed: int = 1) -> tuple[Readings, np.ndarray]:
    rng = np.random.default_rng(seed)
    probe = SyntheticProbe(random_thermal_truth(rng), Noise(10.0, 0.002), rng=rng,
                           reference=FieldReference(50_000.0, 65.0), channel_lag_s=60.0)
    att = np.array([(a, th, p) for a in (0, 90, 180, 270) for th in (30, 90, 150)
                    for p in (0, 120, 240)], dtype=float)
    idx = np.arange(n) % len(att)
    t = np.arange(n) * 5.0
    mag, acc, temp = probe.sample_many(att[idx, 0], att[idx, 1], att[idx, 2], t,
                                       25.0 + t / 20.0)
    return Readings.from_degrees(att[idx, 0], att[idx, 1], att[idx, 2], mag, acc, temp,
                                 attitude_id=idx), t


@pytest.mark.parametrize("name", ["max_lag_s", "smooth_s", "bin_c", "tau_s"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -1.0, "60", True])
def test_fit_with_lag_refuses_a_bad_parameter_in_one_line(name, bad):
    r, t = _ramp()
    with pytest.raises(CalibrationInputError) as exc:
        fit_with_lag(r, t, fit, FieldReference(50_000.0, 65.0), **{name: bad})
    msg = str(exc.value)
    assert "\n" not in msg and f"channel lag: {name}: expected a finite number" in msg, msg


@pytest.mark.parametrize("name", ["max_lag_s", "smooth_s", "bin_c"])
def test_a_zero_width_or_range_is_refused_and_a_zero_tau_is_not(name):
    r, t = _ramp()
    with pytest.raises(CalibrationInputError, match=f"{name}: expected a finite number > 0"):
        fit_with_lag(r, t, fit, FieldReference(50_000.0, 65.0), **{name: 0.0})
    res, _ = fit_with_lag(r, t, fit, FieldReference(50_000.0, 65.0), tau_s=0,
                          diagnose=False)
    assert res.temperature is not None and res.temperature.channel_lag is not None
    assert res.temperature.channel_lag.tau_s == 0.0


@settings(max_examples=50, deadline=None)
@given(st.permutations(list(range(40))), st.floats(0.0, 600.0), st.floats(5.0, 300.0))
def test_the_sensors_temperature_does_not_depend_on_the_readings_order(perm, tau, smooth):
    # a session's readings come in plan order; the lag is a matter of time order alone
    t = np.cumsum(np.linspace(1.0, 9.0, 40))
    temp = 25.0 + 0.03 * t + 2.0 * np.sin(t / 50.0)
    r = Readings.from_degrees(np.zeros(40), np.full(40, 90.0), np.zeros(40),
                              np.zeros((40, 3)), None, temp)
    lag = ChannelLag(tau, 0.0, smooth)
    want = sensor_temperature(t, temp, tau, smooth)
    order = np.array(perm)
    got = at_sensor_temperature(r.subset(order), t[order], lag).temp_c
    np.testing.assert_allclose(got, want[order], rtol=0, atol=1e-9)
