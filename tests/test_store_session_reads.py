"""Reading one session costs the same however many other sessions the SQLite file holds:
`reanalyze --all` reads every session, so a read that walks every stored reading (or
every attempt) makes the pass quadratic in the size of the store (at 2,000 sessions the
raw digest's readings took 0.3 s a session, a full scan of the readings table).

The work is counted in SQLite's virtual-machine steps (a progress handler), not timed:
the same count on any machine."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from procedures.analysis import prepare_fit
from procedures.store import SessionStore
from tests.bulk_sessions import synthesise

STEP = 50  # VM instructions per progress-handler call

READS: dict[str, Callable[[SessionStore, int], object]] = {
    "next_plan_index": lambda s, sid: s.next_plan_index(sid),
    "done": lambda s, sid: s.done(sid),
    "attempts": lambda s, sid: s.attempts(sid),
    "acquisition": lambda s, sid: s.acquisition(sid),
    "raw_digest": lambda s, sid: s.raw_digest(sid),
    "count_readings": lambda s, sid: s.count_readings(sid),
    "readings_fingerprint": lambda s, sid: s.readings_fingerprint(sid),
    "fits": lambda s, sid: s.fits(sid),
    "prepare_fit": lambda s, sid: prepare_fit(s, sid, reason="reanalyze"),
}


def _store(path: Path, n: int) -> SessionStore:
    store = SessionStore(path)
    for i in range(n):
        synthesise(store, seed=i, serial=f"SN-{i % 3}", n_fit=12, n_verify=4,
                   per_attitude=6, settle=2, fit=i == 0)
    return store


def _steps(store: SessionStore, read: Callable[[SessionStore, int], object]) -> int:
    calls = 0

    def count() -> int:
        nonlocal calls
        calls += 1
        return 0  # go on

    store._db.set_progress_handler(count, STEP)
    try:
        read(store, 1)
    finally:
        store._db.set_progress_handler(None, STEP)
    return calls * STEP


def test_a_sessions_reads_do_not_grow_with_the_other_sessions(tmp_path):
    small, large = _store(tmp_path / "small.sqlite", 2), _store(tmp_path / "large.sqlite", 24)
    try:
        counts = {name: (_steps(small, read), _steps(large, read))
                  for name, read in READS.items()}
        # the same rows are read: the same work, but for a B-tree a level deeper
        grown = {name: c for name, c in counts.items() if c[1] > 1.3 * c[0] + 4 * STEP}
        assert not grown, f"steps with 2 sessions, 24 sessions: {grown}"
    finally:
        small.close()
        large.close()
