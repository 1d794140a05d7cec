"""calibration.acceptance: the one decision rule, as pure functions; and the bench file
that states it (rule, turntable accuracy, certificate template) with file:line errors."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibration import acceptance as acc
from procedures.bench import Bench, parse_bench, sim_bench
from procedures.errors import ProceduresInputError

TOL = {"azimuth": 0.3, "zenith": 0.1, "toolface": 0.1, "total_field": 300.0, "dip": 0.25}


def _row(att: int = 1, **after: float) -> acc.Row:
    full = {q: 0.0 for q in acc.QUANTITIES}
    full.update(after)
    return acc.row(att, full, {}, axis_accuracy_deg=0.01)


def test_u_combines_rectangular_turntable_accuracy_with_scatter():
    # 0.01 deg rectangular: u = 0.01/sqrt(3); no scatter: U = 2u
    assert acc.expanded_uncertainty(0.01, None) == pytest.approx(2 * 0.01 / math.sqrt(3))
    assert acc.expanded_uncertainty(0.0, 0.003) == pytest.approx(0.006)
    assert acc.expanded_uncertainty(0.03, 0.004) == pytest.approx(
        2 * math.hypot(0.03 / math.sqrt(3), 0.004))


def test_field_qc_u_ignores_the_turntable():
    r = acc.row(1, {"total_field": 10.0, "dip": 0.01}, {"total_field": 2.0, "dip": 0.001}, 0.5)
    assert r.u_k2["total_field"] == 4.0 and r.u_k2["dip"] == 0.002


def test_a_value_just_inside_tolerance_fails_guarded_and_passes_simple():
    r = _row(7, zenith=0.095)  # U = 0.0115 deg: 0.095 + 0.0115 > 0.1
    guarded = acc.decide([r], TOL, "guarded")
    simple = acc.decide([r], TOL, "simple")
    assert guarded.verdict == "FAIL" and simple.verdict == "PASS"
    (f,) = guarded.findings
    assert (f.attitude, f.quantity, f.outside_tolerance) == (7, "zenith", False)
    assert "inside the guard band" in f.sentence()
    assert guarded.reasons() == [
        "zenith error after correction fails at 1 attitude(s) (1 within it but inside the "
        "guard band); worst at attitude 7: |e| = 0.095 deg, U = 0.0115 deg, tolerance 0.1 deg"]


def test_an_error_beyond_tolerance_fails_both_rules_and_is_outside():
    r = _row(2, azimuth=-0.31)
    for rule in acc.RULES:
        d = acc.decide([r], TOL, rule)
        assert not d.passed and d.findings[0].outside_tolerance
        assert d.rule_name == acc.RULE_NAMES[rule] and d.rule_text == acc.RULE_TEXTS[rule]


def test_angles_wrap_and_round_to_the_certificate_resolution():
    r = acc.row(1, {"azimuth": 359.99979, "toolface": None, "zenith": math.nan}, {}, 0.01)
    assert r.after["azimuth"] == -0.0002 and r.after["toolface"] is None
    assert r.after["zenith"] is None and r.u_k2["zenith"] is None


def test_unknown_rule_is_refused():
    with pytest.raises(ValueError, match="guarded, simple"):
        acc.decide([], TOL, "lenient")


def test_findings_round_trip_through_a_plain_dict():
    (f,) = acc.decide([_row(3, dip=0.3)], TOL).findings
    assert acc.Finding.from_dict(f.to_dict()) == f


@given(e=st.floats(-1, 1), u=st.floats(0, 0.5), t=st.floats(0.001, 1))
def test_guarded_is_never_more_lenient_than_simple(e, u, t):
    if acc.fails(e, u, t, "simple"):
        assert acc.fails(e, u, t, "guarded")
    # and with U = 0 the two rules are one
    assert acc.fails(e, 0.0, t, "guarded") == acc.fails(e, 0.0, t, "simple")


@given(st.lists(st.tuples(st.sampled_from(acc.QUANTITIES), st.floats(-0.5, 0.5)),
                max_size=8), st.sampled_from(acc.RULES))
def test_verdict_is_pass_exactly_when_there_are_no_findings(errors, rule):
    rows = [_row(i, **{q: e}) for i, (q, e) in enumerate(errors)]
    d = acc.decide(rows, TOL, rule)
    assert d.passed == (not d.findings)
    assert all(f.outside_tolerance == (abs(f.error) > f.tolerance) for f in d.findings)


# ------------------------------------------------------------------ the bench file
BENCH = """\
[bench]
id = "B1"
lab = "Lab"

[location]
latitude_deg = 55.7
longitude_deg = 37.6

[field]
source = "measured"
total_nt = 50000
dip_deg = 65

[turntable]
{turntable}

[tolerances]
{tolerances}

[tolerances.default]
azimuth_deg = 0.3
{extra}"""


def _parse(tmp_path, turntable="axis_accuracy_deg = 0.02", tolerances="", extra=""):
    f = tmp_path / "bench.toml"
    f.write_text(BENCH.format(turntable=turntable, tolerances=tolerances, extra=extra))
    return parse_bench(f.read_text(), f), f


def test_bench_states_rule_and_accuracy_and_the_session_keeps_them(tmp_path):
    b, _ = _parse(tmp_path, tolerances='decision_rule = "simple"')
    assert (b.decision_rule, b.axis_accuracy_deg) == ("simple", 0.02)
    again = Bench.from_dict(b.to_dict())
    assert (again.decision_rule, again.axis_accuracy_deg) == ("simple", 0.02)
    assert sim_bench().decision_rule == "guarded" and sim_bench().axis_accuracy_deg == 0.01


def test_the_default_rule_is_guarded(tmp_path):
    b, _ = _parse(tmp_path)
    assert b.decision_rule == "guarded"
    assert set(b.tolerances) == {"default"}


def test_a_session_recorded_before_the_rule_was_stated_reads_as_guarded():
    d = sim_bench().to_dict()
    for k in ("decision_rule", "axis_accuracy_deg", "certificate"):
        d.pop(k)
    old = Bench.from_dict(d)
    assert (old.decision_rule, old.axis_accuracy_deg, old.certificate) == ("guarded", None, {})


@pytest.mark.parametrize(("kwargs", "line", "message"), [
    ({"tolerances": 'decision_rule = "lenient"'}, 18,
     "tolerances.decision_rule: expected one of guarded, simple, got 'lenient'"),
    ({"turntable": "axis_accuracy_deg = 2"}, 15,
     "turntable.axis_accuracy_deg: expected the turntable's axis accuracy in degrees from "
     "0 to 1, got 2"),
    ({"turntable": "axis_accuracy_deg = -0.01"}, 15,
     "turntable.axis_accuracy_deg: expected a positive number"),
    ({"turntable": 'profile = "turntable-tcp"'}, 14,
     "turntable: the guarded decision rule (the default) needs the turntable's accuracy"),
    ({"extra": '[certificate]\ntemplate = "nope.typ"\n'}, 23,
     "certificate.template: no template file"),
    ({"extra": '[certificate]\nstyle = "x"\n'}, 23,
     "certificate.style: unknown key (expected one of: template)"),
])
def test_bench_errors_name_file_line_and_key(tmp_path, kwargs, line, message):
    with pytest.raises(ProceduresInputError) as exc:
        _parse(tmp_path, **kwargs)
    msg = str(exc.value)
    assert msg.startswith(f"{tmp_path / 'bench.toml'}:{line}: {message}"), msg
    assert "\n" not in msg


def test_simple_rule_needs_no_turntable_accuracy(tmp_path):
    b, _ = _parse(tmp_path, turntable='profile = "turntable-tcp"',
                  tolerances='decision_rule = "simple"')
    assert b.axis_accuracy_deg is None


def test_certificate_template_resolves_against_the_bench_files_folder(tmp_path):
    (tmp_path / "styles").mkdir()
    (tmp_path / "styles" / "ours.typ").write_text("// a lab's own template\n")
    b, _ = _parse(tmp_path, extra='[certificate]\ntemplate = "styles/ours.typ"\n')
    assert b.certificate["template"] == str((tmp_path / "styles" / "ours.typ").resolve())
