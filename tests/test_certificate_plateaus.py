"""The verdict of a certificate over temperature (PASS only if every plateau passes) and
the firmware's polynomial table, as pure functions."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.thermal import Degrees, model_at
from reports.content import PlateauDecision, over_plateaus, plateau_verdict_word
from reports.firmware import poly_table


def decision(t: float, passed: bool | None) -> PlateauDecision:
    return PlateauDecision(setpoint_c=t, mean_temp_c=t + 0.2, role="fit", n_attitudes=36,
                           passed=passed, worst_finding=None if passed else "azimuth 0.7 deg",
                           checks={})


@settings(deadline=None)  # timing is never a pass/fail assertion
@given(st.sampled_from(["PASS", "FAIL"]), st.lists(st.sampled_from([True, False, None]),
                                                   max_size=6))
def test_pass_only_when_the_attitudes_and_every_plateau_pass(attitudes, passed):
    decisions = [decision(25.0 + 30 * k, p) for k, p in enumerate(passed)]
    reasons = [] if attitudes == "PASS" else ["azimuth failed at 2 attitudes"]
    verdict, out = over_plateaus(attitudes, reasons, decisions)
    assert (verdict == "PASS") == (attitudes == "PASS" and all(p is True for p in passed))
    # the attitudes' reasons first, then one per plateau that did not pass, naming it
    assert out[: len(reasons)] == reasons
    not_passed = [d for d in decisions if d.passed is not True]
    assert len(out) == len(reasons) + len(not_passed)
    for line, d in zip(out[len(reasons):], not_passed, strict=True):
        assert line.startswith(f"plateau {d.setpoint_c!r} deg C (fit, mean ")
        assert plateau_verdict_word(d.passed) in line


@settings(deadline=None, max_examples=300)
@given(st.integers(0, 4), st.integers(0, 4), st.integers(0, 4),
       st.floats(-120.0, 150.0), st.integers(0, 2**32 - 1))
def test_the_firmware_table_evaluates_to_the_models_k_and_o(off, sens, mis, dt, seed):
    degrees = Degrees(off, sens, mis)
    terms = degrees.terms()
    coefs = np.random.default_rng(seed).normal(size=len(terms))
    triad = {"coefficients": [{"element": t.element, "power": t.power, "value": float(c)}
                              for t, c in zip(terms, coefs, strict=True)]}
    table = np.array(poly_table(triad))
    e = table @ dt ** np.arange(table.shape[1])  # what the C function sums, per element
    K, o = model_at(coefs, terms, np.array([dt]))
    scale = 1.0 + np.abs(table).sum(axis=1) * max(1.0, abs(dt)) ** table.shape[1]
    assert np.all(np.abs(e[:9] - K[0].ravel()) <= 1e-12 * scale[:9])
    assert np.all(np.abs(e[9:] - o[0]) <= 1e-12 * scale[9:])
