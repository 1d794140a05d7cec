"""The simulated world's clock can change speed (a thermal run soaks fast, moves in real
time) without its time jumping back or being refused a bad scale."""

from __future__ import annotations

import pytest

from drivers.sim.world import World


def test_world_time_never_goes_back_across_scale_changes():
    w = World(time_scale=50.0)
    seen = [w.now()]
    for scale in (1.0, 1000.0, 0.5, 100.0, 1.0):
        seen.append(w.now())
        w.set_time_scale(scale)
        assert w.time_scale == scale
        seen.append(w.now())
    assert seen == sorted(seen)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_a_scale_that_is_not_positive_is_refused(bad):
    w = World()
    with pytest.raises(ValueError, match="time_scale must be > 0"):
        w.set_time_scale(bad)
    assert w.time_scale == 1.0
