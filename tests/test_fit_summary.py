"""The typed fit summary reads every stored summary and writes back the same JSON."""

from __future__ import annotations

import json

from hypothesis import given
from hypothesis import strategies as st

from calibration.acceptance import QUANTITIES, UNITS
from procedures.fit_summary import FitSummary

STORED = {  # a summary as procedures.analysis stores it (FAIL in the guard band)
    "passed": False, "verdict": "FAIL", "rule": "guarded",
    "decision_rule": "guarded acceptance, w = U (ILAC-G8:09/2019 4.2.3)",
    "decision_rule_text": "PASS when ...", "axis_accuracy_deg": 0.15,
    "findings": [{"attitude": 3, "quantity": "zenith", "error": 0.01, "u_k2": 0.17,
                  "tolerance": 0.1, "unit": "deg", "outside_tolerance": False}],
    "worst_finding": "zenith at attitude 3: ...", "reasons": ["zenith ..."],
    "tolerance_model": "default",
    "checks": {q: {"max_abs": 0.01, "limit": 0.1, "unit": UNITS[q], "ok": q != "zenith"}
               for q in QUANTITIES},
    "verified_on": "held-out attitudes", "n_fit_attitudes": 12, "n_verify_attitudes": 2,
    "verification": {"after": {"azimuth": {"rms": 0.012, "max_abs": 0.02, "mean": 0.0}}},
    "alpha0_deg": 1.5, "dip_deg": 65.0, "raw_sha256": "ab" * 32,
}


def test_stored_summary_round_trips_key_for_key():
    s = FitSummary.from_dict(json.loads(json.dumps(STORED)))
    assert s.to_dict() == STORED
    assert s.check_state("zenith") == "GUARD BAND" and s.check_state("azimuth") == "ok"
    assert s.headline() == "FAIL (held-out attitudes, 2 attitudes)"
    assert s.lines()[1] == "FAIL because zenith at attitude 3: ..."


def test_an_older_summary_with_fewer_keys_still_loads_and_reads():
    old = {"passed": True, "checks": {"azimuth": {"max_abs": None, "limit": 0.3,
                                                 "unit": "deg", "ok": True}},
           "note": "written by an older magbench"}
    s = FitSummary.from_dict(old)
    assert s.verdict == "PASS" and s.findings == () and s.decision_rule is None
    assert s.lines() == ["decision rule: not stated",
                         "azimuth      max |error|        n/a deg limit 0.3 ok"]
    assert s.to_dict()["note"] == "written by an older magbench"  # kept, not dropped


@given(st.dictionaries(st.sampled_from(QUANTITIES), st.tuples(
    st.one_of(st.none(), st.floats(allow_nan=False, allow_infinity=False)),
    st.floats(min_value=0, max_value=1e6), st.booleans())))
def test_any_checks_print_one_line_each(checks):
    d = {"passed": all(ok for _, _, ok in checks.values()),
         "checks": {q: {"max_abs": v, "limit": lim, "unit": UNITS[q], "ok": ok}
                    for q, (v, lim, ok) in checks.items()}}
    s = FitSummary.from_dict(d)
    lines = s.lines()
    assert [ln.split()[0] for ln in lines[1:]] == list(checks)
    assert FitSummary.from_dict(s.to_dict()) == s


def test_a_thermal_summary_keeps_its_plateau_verdicts_typed():
    d = dict(STORED, plateaus=[
        {"setpoint_c": 25.0, "mean_temp_c": 25.1, "role": "fit", "n_attitudes": 36,
         "passed": True, "worst_finding": None,
         "checks": {"azimuth": {"max_abs": 0.02, "limit": 0.3, "unit": "deg", "ok": True}}},
        {"setpoint_c": 85.0, "mean_temp_c": 84.7, "role": "verify", "n_attitudes": 12,
         "passed": False, "worst_finding": "azimuth at attitude 7: ...",
         "checks": {"azimuth": {"max_abs": 0.4, "limit": 0.3, "unit": "deg", "ok": False}}}])
    s = FitSummary.from_dict(json.loads(json.dumps(d)))
    assert [p.setpoint_c for p in s.plateaus] == [25.0, 85.0]
    assert s.plateaus[1].passed is False and not s.plateaus[1].checks["azimuth"].ok
    assert "plateaus" not in s.extra and s.to_dict() == d
    assert "plateaus" not in FitSummary.from_dict(STORED).to_dict()  # older keys unchanged
