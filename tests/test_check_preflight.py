"""The pre-flight's file checks as pure functions: field, plan size, limits, duplicates,
store; unit and hypothesis tests."""

from __future__ import annotations

import dataclasses
import sqlite3

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from drivers.profiles import load_turntable_profile, reference_profile
from procedures import preflight as pf
from procedures.bench import sim_bench
from procedures.procedure import load_procedure

PROFILE = load_turntable_profile(reference_profile("turntable-tcp"))


def with_field(**kw):
    b = sim_bench()
    return dataclasses.replace(b, field=dataclasses.replace(b.field, **kw))


@pytest.mark.parametrize("kw,word", [({"dip_deg": 90.0}, "90 deg: expected a dip"),
                                     ({"dip_deg": -90.0}, "-90 deg: expected a dip"),
                                     ({"total_nt": float("nan")}, "nan"),
                                     ({"dip_deg": float("inf")}, "inf"),
                                     ({"total_nt": 5000.0}, "5000 nT"),
                                     ({"total_nt": 1e308}, "nT")])
def test_an_unusable_field_fails_and_says_what(kw, word):
    c = pf.field_check(with_field(**kw))
    assert not c.ok and word in c.detail


def test_the_simulated_benchs_field_is_usable():
    assert pf.field_check(sim_bench()).ok


@pytest.mark.parametrize("name", ["quick-12", "standard-36", "full-72", "verification"])
def test_every_builtin_procedure_passes_on_the_reference_table(name):
    checks = pf.plan_checks(pf.plan_of(load_procedure(name)), PROFILE)
    assert all(c.ok for c in checks), [c.line() for c in checks]


def test_a_plan_beyond_the_limit_is_refused_without_looking_at_pairs():
    plan = [(f"K{i}", "fit", float(i % 360), 45.0, 0.0) for i in range(pf.MAX_ATTITUDES
                                                                        + 1)]
    checks = pf.plan_checks(plan, PROFILE)
    assert [c.ok for c in checks] == [False]
    assert str(pf.MAX_ATTITUDES) in checks[0].detail


def test_duplicates_and_a_held_out_attitude_equal_to_a_fit_one():
    plan = [("A", "fit", 0.0, 45.0, 0.0), ("B", "fit", 360.0, 45.0, 0.0),
            ("C", "fit", 90.0, 45.0, 0.0), ("V", "verify", 90.0, 45.0, 0.0)]
    c = pf.duplicates_check(plan)
    assert not c.ok
    assert "A and B are the same attitude" in c.detail
    assert "C and V are a held-out attitude equal to a fit attitude" in c.detail


angle = st.floats(-400, 400, allow_nan=False)


@given(st.lists(st.tuples(angle, angle, angle), min_size=1, max_size=20))
def test_limits_check_passes_exactly_when_every_angle_is_inside(angles):
    plan = [(f"K{i}", a, t, p) for i, (a, t, p) in enumerate(angles)]
    inside = all(ax.min_deg <= v <= ax.max_deg for a in angles
                 for ax, v in zip(PROFILE.axes, a, strict=True))
    c = pf.limits_check(plan, PROFILE)
    assert c.ok == inside
    if not inside:
        assert "outside" in c.detail


def _apart(a, b):
    """Two attitudes farther apart than the checker's tolerance on some axis."""
    return any(abs((x - y + 180.0) % 360.0 - 180.0) > 2 * pf.SAME_ATTITUDE_DEG
               for x, y in zip(a, b, strict=True))


# Distinct beyond the tolerance: hypothesis found 0 and 3e-224 deg, "unique" as floats but
# the same attitude, so the checker named that pair (and stopped listing) instead of "again".
@given(st.lists(st.tuples(angle, angle, angle), min_size=1, max_size=12, unique=True))
def test_a_repeated_attitude_is_always_found(angles):
    assume(all(_apart(a, b) for i, a in enumerate(angles) for b in angles[:i]))
    plan = [(f"K{i}", "fit", *a) for i, a in enumerate(angles)]
    plan.append(("again", "fit", *angles[0]))
    c = pf.duplicates_check(plan)
    assert not c.ok and "again" in c.detail


def test_store_check(tmp_path):
    assert pf.store_check(tmp_path / "new" / "s.sqlite").ok       # created on the first run
    assert not pf.store_check(tmp_path).ok                       # a folder
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"not a database at all" * 100)
    c = pf.store_check(junk)
    assert not c.ok and "not a session store" in c.detail
    good = tmp_path / "good.sqlite"
    sqlite3.connect(good).close()
    assert pf.store_check(good).ok
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert not pf.store_check(blocker / "s.sqlite").ok           # under a file


def test_store_check_names_a_store_locked_for_writing(tmp_path):
    path = tmp_path / "s.sqlite"
    con = sqlite3.connect(path, isolation_level=None)
    con.execute("CREATE TABLE t (x)")
    con.execute("BEGIN IMMEDIATE")
    try:
        c = pf.store_check(path)
    finally:
        con.execute("ROLLBACK")
        con.close()
    assert not c.ok and "locked" in c.detail
