"""The verdict of a certificate over temperature: PASS only if every plateau passes."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from reports.content import PlateauDecision, over_plateaus, plateau_verdict_word


def decision(t: float, passed: bool | None) -> PlateauDecision:
    return PlateauDecision(setpoint_c=t, mean_temp_c=t + 0.2, role="fit", n_attitudes=36,
                           passed=passed, worst_finding=None if passed else "azimuth 0.7 deg",
                           checks={})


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
