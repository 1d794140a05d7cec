"""Move-time model and order optimisation."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from procedures.bench import Kinematics
from procedures.ordering import axis_time, lower_bound, move_time, optimise, tour_time

KIN = Kinematics(speed_deg_s=20.0, accel_deg_s2=40.0, overhead_s=0.0)


def test_trapezoid_and_triangle():
    # 100 deg at 20 deg/s, 40 deg/s^2: 0.5 s ramps (10 deg), 80 deg cruising: 4 + 0.5 s
    assert np.isclose(axis_time(100.0, 20.0, 40.0), 5.5)
    # 4 deg never reaches full speed: 2 * sqrt(4 / 40)
    assert np.isclose(axis_time(4.0, 20.0, 40.0), 2 * np.sqrt(0.1))


def test_axes_move_together_and_wrap():
    assert np.isclose(move_time((0, 0, 0), (100, 10, 50), KIN), 5.5)
    assert np.isclose(move_time((350, 0, 0), (10, 0, 0), KIN), axis_time(20.0, 20.0, 40.0))
    assert np.isclose(move_time((0, 0, 0), (0, 0, 350), KIN), axis_time(10.0, 20.0, 40.0))
    # theta does not wrap
    assert np.isclose(move_time((0, 170, 0), (0, 10, 0), KIN), axis_time(160.0, 20.0, 40.0))


angles = st.tuples(st.floats(0, 359), st.floats(0, 180), st.floats(0, 359))


@settings(max_examples=30, deadline=None)
@given(st.lists(angles, min_size=2, max_size=6))
def test_bound_below_optimum_below_written(points):
    start = (0.0, 0.0, 0.0)
    order = optimise(start, points, KIN)
    assert sorted(order) == list(range(len(points)))
    opt = tour_time(start, [points[i] for i in order], KIN)
    brute = min(tour_time(start, list(p), KIN) for p in itertools.permutations(points))
    lb = lower_bound(start, points, KIN)
    assert lb <= brute + 1e-9
    assert brute <= opt + 1e-9
    assert opt <= tour_time(start, points, KIN) + 1e-9
