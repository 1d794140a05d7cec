"""A ramp's held-out band (`[ramp] holdout_c`, issue 13): which stored readings the fit
leaves out and the verification gets (procedures.ramp_holdout.split), and that the split
loses, adds or changes no reading."""

from __future__ import annotations

from collections import Counter

from hypothesis import given
from hypothesis import strategies as st

from procedures.ramp_holdout import band_mask, ramp_plateau, split
from procedures.store import PlanEntry, PlateauRow, ReadingRow

RAMP_IDX, HELD_IDX = 0, 1
SOAK = {"band_c": 1.0, "max_slope_c_per_min": 0.05, "window_s": 300.0, "timeout_s": 7200.0}


def reading(seq: int, temp_c: float) -> ReadingRow:
    return ReadingRow(1.8e9 + seq, seq, seq * 100, (2e4, 0.0, 4e4), (0.0, 0.0, 9.8), temp_c)


def entry(idx: int, role: str, plateau: int | None) -> PlanEntry:
    return PlanEntry(idx, f"e{idx}", role, 0.0, 45.0, 0.0, plateau)


def acquisition(visits: list[list[float]], held: list[float]) -> list:
    """Ramp visits (fit, at the ramp's plateau) with the given temperatures, then one
    soaked held-out attitude."""
    out, seq = [], 0
    for i, temps in enumerate(visits):
        out.append((entry(i, "fit", RAMP_IDX), f"done{i}",
                    [reading(seq + k, t) for k, t in enumerate(temps)]))
        seq += len(temps)
    out.append((entry(len(visits), "verify", HELD_IDX), "done-held",
                [reading(seq + k, t) for k, t in enumerate(held)]))
    return out


def test_the_ramp_plateau_is_found_by_its_key():
    rows = [PlateauRow(0, "ramp", "fit", 25.0, SOAK), PlateauRow(1, "T090", "verify", 90.0, SOAK)]
    assert ramp_plateau(rows) == 0
    assert ramp_plateau(rows[1:]) is None


def test_readings_inside_the_band_go_to_the_verify_share_and_the_rest_stay_fitted():
    acq = acquisition([[70.0, 79.9, 80.0], [90.0, 95.0], [100.0, 100.1]], held=[90.0, 90.1])
    out = split(acq, RAMP_IDX, (80.0, 100.0))
    shares = [(e.idx, e.role, [r.temp_c for r in rows]) for e, _, rows in out]
    assert shares == [(0, "fit", [70.0, 79.9]), (0, "verify", [80.0]),
                      (1, "verify", [90.0, 95.0]),
                      (2, "fit", [100.1]), (2, "verify", [100.0]),
                      (3, "verify", [90.0, 90.1])]  # the soaked held-out attitude as it was
    # each share keeps its visit's attempt: the reading ids the certificate cites
    assert [d for _, d, _ in out] == ["done0", "done0", "done1", "done2", "done2", "done-held"]
    assert band_mask(out, RAMP_IDX, "verify").tolist() == [True, True, True, True, False, False]


def test_without_a_band_or_a_ramp_nothing_moves():
    acq = acquisition([[85.0, 90.0]], held=[90.0])
    assert split(acq, RAMP_IDX, None) is acq
    assert split(acq, None, (80.0, 100.0)) is acq
    # a room-temperature session's entries are at plateau None: none is a ramp's
    room = [(entry(0, "verify", None), "done0", [reading(0, 25.0)])]
    assert band_mask(room, None, "verify").tolist() == [False]


temps = st.floats(min_value=-40.0, max_value=200.0, allow_nan=False)


@given(st.lists(st.lists(temps, min_size=1, max_size=6), min_size=1, max_size=8),
       st.lists(temps, min_size=1, max_size=4), temps, st.floats(min_value=0.0, max_value=50.0))
def test_the_split_keeps_every_reading_once_and_only_moves_the_bands(visits, held, lo, width):
    acq = acquisition(visits, held)
    out = split(acq, RAMP_IDX, (lo, lo + width))
    before = Counter(r for _, _, rows in acq for r in rows)
    after = Counter(r for _, _, rows in out for r in rows)
    assert before == after  # none lost, added or changed
    for e, _, rows in out:
        assert rows  # no empty share
        if e.plateau == RAMP_IDX:
            inside = [lo <= r.temp_c <= lo + width for r in rows]
            assert all(inside) if e.role == "verify" else not any(inside)
        else:
            assert e.role == "verify" and len(rows) == len(held)
