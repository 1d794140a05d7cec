"""The ETA's arithmetic (procedures.estimate.remaining_s): the attitudes left, the soaks
still to come and an unfinished ramp's schedule, in wall seconds of a bench whose soaks
and ramps may run faster than the wall clock (a simulated one)."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from procedures.estimate import (
    ROOM_C,
    PlateauLeft,
    RampLeft,
    remaining_s,
    soak_s,
    soaks_left_s,
    soaks_s,
)
from procedures.procedure import Plateau, RampSpec, SoakRule

temps = st.floats(min_value=-40.0, max_value=180.0, allow_nan=False)
rules = st.builds(SoakRule, band_c=st.floats(0.1, 5.0), max_slope_c_per_min=st.just(0.05),
                  window_s=st.floats(0.0, 1800.0), timeout_s=st.floats(60.0, 20000.0))
plateaus = st.lists(st.builds(PlateauLeft, rules, temps), max_size=6)
ramps = st.builds(RampSpec, from_c=temps, to_c=temps, rate_c_per_min=st.floats(0.1, 10.0),
                  hold_min=st.floats(0.0, 120.0), down_to_c=st.one_of(st.none(), temps),
                  attitudes=st.just(("A",)), readings=st.just(4))


def close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-6)


@given(temps, plateaus, rules, temps)
def test_one_more_plateau_to_run_never_gives_less_time(here, left, rule, setpoint):
    more = [*left, PlateauLeft(rule, setpoint)]
    assert remaining_s(3, 10.0, here, more) >= remaining_s(3, 10.0, here, left)


@given(temps, plateaus.filter(bool))
def test_a_plateau_soaked_already_never_gives_more_time(here, left):
    soaked = [PlateauLeft(left[0].rule, left[0].setpoint_c, soak=False), *left[1:]]
    assert remaining_s(0, 0.0, here, soaked) <= remaining_s(0, 0.0, here, left)
    # what it saves is its own soak, the next ones still start from its setpoint
    saved = remaining_s(0, 0.0, here, left) - remaining_s(0, 0.0, here, soaked)
    assert close(saved, soak_s(here, left[0].rule, left[0].setpoint_c))


@given(temps, plateaus, st.floats(1.0, 1000.0), st.integers(0, 50), st.floats(0.0, 60.0))
def test_a_soak_scale_divides_the_soak_part_exactly(here, left, scale, n, per):
    soaks = soaks_left_s(here, left)
    plain = remaining_s(n, per, here, left)
    fast = remaining_s(n, per, here, left, soak_scale=scale)
    assert close(plain - fast, soaks - soaks / scale)
    assert close(fast, n * per + soaks / scale)


@given(ramps, st.floats(1.0, 100.0))
def test_a_ramp_not_started_counts_its_whole_schedule_scaled(spec, scale):
    left = remaining_s(0, 5.0, ROOM_C, (), RampLeft(spec, "up"), ramp_scale=scale)
    assert close(left, spec.schedule_s() / scale)


@given(ramps, st.sampled_from(["up", "hold", "down"]), st.floats(0.0, 1e4),
       st.floats(0.0, 1e4))
def test_time_in_a_ramp_stage_never_adds_time(spec, stage, a, b):
    if stage == "down" and spec.down_to_c is None:
        stage = "hold"
    early, late = sorted((a, b))
    assert (RampLeft(spec, stage, late).schedule_left_s()
            <= RampLeft(spec, stage, early).schedule_left_s())
    assert RampLeft(spec, stage, late).schedule_left_s() >= 0.0


def test_a_ramp_in_its_hold_has_the_rest_of_the_hold_and_the_way_down():
    spec = RampSpec(25.0, 150.0, 5.0, 40.0, 25.0, ("A",), 4)
    left = RampLeft(spec, "hold", 10 * 60.0).schedule_left_s()
    assert math.isclose(left, (30.0 + 125.0 / 5.0) * 60.0, rel_tol=1e-9)
    assert RampLeft(spec, "done").schedule_left_s() == 0.0


def test_a_ramp_whose_entries_are_not_all_visited_goes_on_until_they_are():
    spec = RampSpec(25.0, 30.0, 5.0, 0.0, None, ("A",), 4)
    over = RampLeft(spec, "hold", 60.0, unvisited=4, visit_s=3.0)  # the schedule is over
    assert math.isclose(remaining_s(0, 9.0, ROOM_C, (), over), 12.0)


def test_the_procedures_soak_estimate_is_the_eta_from_the_room():
    rule = SoakRule(band_c=1.0, window_s=300.0, timeout_s=7200.0)
    ramp = RampSpec(30.0, 90.0, 2.0, 10.0, 40.0, ("A",), 4)
    procedure = [Plateau("ramp", 30.0, "fit", ("A",), rule, ramp),
                 Plateau("T60", 60.0, "fit", ("A",), rule)]
    left = [PlateauLeft(rule, 30.0, end_c=40.0), PlateauLeft(rule, 60.0)]
    eta = remaining_s(0, 0.0, ROOM_C, left, RampLeft(ramp))
    assert math.isclose(eta, soaks_s(procedure), rel_tol=1e-9)
    # the plateau after the ramp soaks from where the ramp left the chamber
    assert math.isclose(soaks_left_s(ROOM_C, left),
                        soak_s(ROOM_C, rule, 30.0) + soak_s(40.0, rule, 60.0), rel_tol=1e-9)
