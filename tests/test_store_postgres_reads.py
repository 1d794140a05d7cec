"""What reading one session for a refit costs on PostgreSQL: a fixed number of waits for
the server whatever the number of attitudes (`acquisition` read each attitude's readings
in a query of its own, so `reanalyze --all`'s processes spent their time waiting, not
fitting), and the same rows as SQLite's store gives for the same session."""

from __future__ import annotations

from procedures.store import SessionStore
from procedures.store.postgres import PostgresStore
from tests.bulk_sessions import synthesise
from tests.test_store_postgres_trips import _trips


def test_a_sessions_acquisition_is_a_few_round_trips_and_the_rows_sqlite_gives(
        pg_url, tmp_path):
    with PostgresStore(pg_url) as pg, SessionStore(tmp_path / "s.sqlite") as lite:
        for store in (pg, lite):
            for seed, n_fit in enumerate((2, 12)):  # 2+1 attitudes, then 12+4
                synthesise(store, seed=seed, serial="SN-1", n_fit=n_fit,
                           n_verify=1 if n_fit == 2 else 4, per_attitude=5, settle=2,
                           fit=False)
        pg.acquisition(1)  # the first call may prepare its statements
        few = _trips(pg, tmp_path / "few.txt", lambda: pg.acquisition(1))
        many = _trips(pg, tmp_path / "many.txt", lambda: pg.acquisition(2))
        assert many == few <= 3, (few, many)
        for sid in (1, 2):
            got, want = pg.acquisition(sid), lite.acquisition(sid)
            assert [(p, d.plan_idx, len(rs)) for p, d, rs in got] == [
                (p, d.plan_idx, len(rs)) for p, d, rs in want]
            assert [rs for _, _, rs in got] == [rs for _, _, rs in want]
