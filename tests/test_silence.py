"""The quiet time of a line counts the reader's polls, not the process's pauses."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.silence import MAX_GAP_S, QuietTimer


def test_a_line_polled_steadily_is_quiet_for_the_time_elapsed() -> None:
    q = QuietTimer(100.0)
    t = 100.0
    for _ in range(30):
        t += 0.02
        quiet = q.poll(t)
    assert quiet == pytest.approx(0.6)
    q.heard(t + 0.01)
    assert q.quiet_s == 0.0 and q.poll(t + 0.03) == pytest.approx(0.02)


def test_a_paused_reader_counts_at_most_one_gap_of_its_pause() -> None:
    # the whole process paused 0.53 s between two polls (the CI failure that led here)
    q = QuietTimer(0.0)
    assert q.poll(0.02) == pytest.approx(0.02)
    assert q.poll(0.55) == pytest.approx(0.02 + MAX_GAP_S)
    assert q.poll(0.57) < 0.5


@given(st.lists(st.floats(min_value=0.0, max_value=2.0), min_size=1, max_size=200))
def test_quiet_time_is_never_more_than_elapsed_nor_less_than_capped_polls(
        gaps: list[float]) -> None:
    q = QuietTimer(0.0)
    t = 0.0
    for g in gaps:
        t += g
        quiet = q.poll(t)
    assert quiet <= t + 1e-9
    assert quiet == pytest.approx(sum(min(g, MAX_GAP_S) for g in gaps))


def test_a_clock_that_steps_back_adds_nothing() -> None:
    q = QuietTimer(10.0)
    assert q.poll(9.0) == 0.0


def test_the_cap_must_be_positive() -> None:
    with pytest.raises(ValueError):
        QuietTimer(0.0, max_gap_s=0.0)
