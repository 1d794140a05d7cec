"""The individuals chart and the Western Electric run rules, on constructed series."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from procedures.control_chart import (
    D2,
    MIN_POINTS,
    Limits,
    TooFewPoints,
    chart,
    limits,
    run_rules,
)

# timing is no pass/fail criterion: a loaded machine must not fail a property
no_deadline = settings(deadline=None)
LIM = Limits(10.0, 1.0)  # every constructed series below is in sigmas about 10


def flags_at(series: list[float]) -> dict[int, set[str]]:
    """The flagged points of `series` under LIM and their rules."""
    return {i: set(f) for i, f in enumerate(run_rules(series, LIM)) if f}


def test_clean_series_has_no_flags() -> None:
    # alternating sides, never beyond 1 sigma: no rule can fire
    series = [10 + (0.8 if i % 2 else -0.6) for i in range(40)]
    assert flags_at(series) == {}


def test_rule_1_one_point_beyond_3_sigma() -> None:
    series = [10.5, 9.5] * 4 + [13.2] + [10.5, 9.5] * 2
    assert flags_at(series) == {8: {"1"}}
    below = [10.5, 9.5] * 4 + [6.7]
    assert flags_at(below) == {8: {"1"}}


def test_rule_2_two_of_three_beyond_2_sigma_same_side() -> None:
    series = [10.5, 9.5] * 3 + [12.4, 10.3, 12.5]
    assert flags_at(series) == {8: {"2"}}
    # the two on opposite sides break nothing
    assert flags_at([10.5, 9.5] * 3 + [12.4, 10.3, 7.5]) == {}


def test_rule_3_four_of_five_beyond_1_sigma_same_side() -> None:
    series = [10.5, 9.5] * 3 + [11.5, 11.2, 10.2, 11.6, 11.4]
    assert flags_at(series) == {10: {"3"}}


def test_rule_4_eight_in_a_row_on_one_side() -> None:
    series = [9.5, 10.5] * 3 + [9.7, 9.4, 9.9, 9.2, 9.6, 9.8, 9.3, 9.5]
    got = flags_at(series)
    assert got == {13: {"4"}}  # the eighth below the mean; the ninth and on would be too
    assert flags_at(series + [9.6]) == {13: {"4"}, 14: {"4"}}


def test_a_point_back_inside_is_not_flagged() -> None:
    # two beyond 2 sigma then one at the mean: the third point ends the window but is fine
    assert flags_at([10.5, 9.5, 12.5, 12.6, 10.0]) == {3: {"2"}}


def test_limits_from_the_average_moving_range() -> None:
    values = [1.0, 3.0, 2.0, 5.0, 4.0]
    lim = limits(values)
    assert lim.mean == pytest.approx(3.0)
    assert lim.sigma == pytest.approx((2 + 1 + 3 + 1) / 4 / D2)
    assert lim.line(-3) == pytest.approx(3.0 - 3 * lim.sigma)


def test_too_few_points_says_how_many_are_needed() -> None:
    with pytest.raises(TooFewPoints, match=f"at least {MIN_POINTS}"):
        limits([1.0] * (MIN_POINTS - 1))


def test_constant_series_has_no_flags() -> None:
    c = chart([0.1] * 12)
    assert c.limits.sigma == 0 and c.out_of_control == []


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
series_st = st.lists(finite, min_size=MIN_POINTS, max_size=40)


@no_deadline
@given(st.lists(st.integers(-10_000, 10_000), min_size=MIN_POINTS, max_size=40),
       st.integers(-20, 20), st.integers(-10_000, 10_000))
def test_flags_do_not_depend_on_units_or_origin(ints: list[int], exp: int,
                                                shift: int) -> None:
    # nT or uT, any offset: the same points are out of control (points within rounding
    # of a line, where either answer is right, are left out)
    xs = [float(v) for v in ints]
    a = chart(xs)
    b = chart([math.ldexp(x, exp) + math.ldexp(shift, exp) for x in xs])
    lim = a.limits

    def near_a_line(w: float) -> bool:
        return lim.sigma > 0 and any(abs(abs(w - lim.mean) / lim.sigma - k) < 1e-9
                                     for k in (0, 1, 2, 3))

    for i in range(len(xs)):
        if not any(near_a_line(w) for w in xs[max(0, i - 7):i + 1]):
            assert a.flags[i] == b.flags[i]


@no_deadline
@given(series_st)
def test_mirrored_series_breaks_the_same_rules(xs: list[float]) -> None:
    lim = Limits(0.0, 1.0)
    assert run_rules(xs, lim) == run_rules([-x for x in xs], lim)


@no_deadline
@given(series_st, series_st)
def test_later_points_never_change_earlier_flags(xs: list[float], more: list[float]) -> None:
    lim = Limits(0.0, 1.0)
    assert run_rules(xs + more, lim)[:len(xs)] == run_rules(xs, lim)


@no_deadline
@given(st.lists(st.floats(-0.99, 0.99), min_size=1, max_size=40))
def test_inside_1_sigma_only_rule_4_can_fire(xs: list[float]) -> None:
    for f in run_rules(xs, Limits(0.0, 1.0)):
        assert f <= {"4"}


@no_deadline
@given(st.lists(st.floats(-2.99, 2.99), min_size=1, max_size=40))
def test_rule_1_never_fires_inside_3_sigma(xs: list[float]) -> None:
    assert all("1" not in f for f in run_rules(xs, Limits(0.0, 1.0)))


@no_deadline
@given(st.lists(st.floats(3.01, 100), min_size=1, max_size=20))
def test_every_point_beyond_3_sigma_is_flagged_by_rule_1(xs: list[float]) -> None:
    assert all("1" in f for f in run_rules(xs, Limits(0.0, 1.0)))
