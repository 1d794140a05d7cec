"""`magbench db copy SQLITE_FILE --to URL` through the CLI against the real test cluster:
sessions, fits and events copied with equal digests; a second copy adds nothing; a
conflict is refused in one line with nothing written; a bad source or URL is one line."""

from __future__ import annotations

import re

import psycopg
import pytest

from procedures.errors import StoreError
from procedures.store import SessionStore
from procedures.store.postgres import PostgresStore
from tests.test_store_cli_faults import magbench, one_error_line
from tests.test_store_digest import reading, record

TABLES = ("sessions", "attempts", "readings", "attempt_done", "events", "fits", "plan",
          "session_files")


def bench_store(path, n=3):
    """An SQLite store of `n` small sessions written through the store API; their ids."""
    store = SessionStore(path)
    ids = [record(store, unit=f"SN-{i}") for i in range(n)]
    store.close()
    return ids


def row_counts(url):
    with psycopg.connect(url, autocommit=True) as conn:
        return {t: conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in TABLES}


def summary(stdout):
    m = re.search(r"copied (\d+) sessions, (\d+) already there, digests equal", stdout)
    assert m, stdout
    return int(m[1]), int(m[2])


def test_a_bench_store_is_copied_with_fits_and_events_and_equal_digests(tmp_path, pg_url):
    path = tmp_path / "bench.sqlite"
    ids = bench_store(path)
    r = magbench("db", "copy", str(path), "--to", pg_url)
    assert r.returncode == 0, r.stderr
    assert summary(r.stdout) == (3, 0)
    src = SessionStore(path, create=False)
    with PostgresStore(pg_url, create=False) as dst:
        uids = dst.session_uids()
        assert len(uids) == 3
        for sid in ids:
            new = uids[src.session(sid).uid]
            assert dst.raw_digest(new) == src.raw_digest(sid)
            assert dst.fits(new) == src.fits(sid)
            assert dst.events(new) == src.events(sid) and dst.events(new)
            assert dst.status(new) == src.status(sid)
    src.close()


def test_a_second_copy_adds_nothing(tmp_path, pg_url):
    path = tmp_path / "bench.sqlite"
    bench_store(path)
    assert magbench("db", "copy", str(path), "--to", pg_url).returncode == 0
    before = row_counts(pg_url)
    again = magbench("db", "copy", str(path), "--to", pg_url)
    assert again.returncode == 0, again.stderr
    assert summary(again.stdout) == (0, 3)
    assert row_counts(pg_url) == before
    # a session recorded on the bench since is the only one the next copy adds
    store = SessionStore(path)
    record(store, unit="SN-new")
    store.close()
    third = magbench("db", "copy", str(path), "--to", pg_url)
    assert summary(third.stdout) == (1, 3)
    assert row_counts(pg_url)["sessions"] == before["sessions"] + 1


def test_a_session_with_other_data_in_both_is_refused_and_nothing_written(tmp_path, pg_url):
    path = tmp_path / "bench.sqlite"
    ids = bench_store(path, n=2)
    assert magbench("db", "copy", str(path), "--to", pg_url).returncode == 0
    store = SessionStore(path)
    uid = store.session(ids[0]).uid
    att = store.start_attempt(ids[0], 1)  # the session goes on on the bench: a new attempt
    store.add_readings(att, [("acquire", reading(20))])
    record(store, unit="SN-later")  # and a new session, which must not be copied either
    store.close()
    before = row_counts(pg_url)
    line = one_error_line(magbench("db", "copy", str(path), "--to", pg_url))
    assert f"session {uid[:12]}: in both stores with different data" in line
    assert row_counts(pg_url) == before


def test_a_missing_or_empty_source_is_one_line_and_not_created(tmp_path, pg_url):
    missing = tmp_path / "none.sqlite"
    line = one_error_line(magbench("db", "copy", str(missing), "--to", pg_url))
    assert str(missing) in line and "does not exist" in line
    assert not missing.exists()
    empty = tmp_path / "empty.sqlite"
    empty.write_bytes(b"")
    line = one_error_line(magbench("db", "copy", str(empty), "--to", pg_url))
    assert str(empty) in line and "0-byte" in line
    assert empty.stat().st_size == 0


def test_a_bad_destination_is_one_line(tmp_path, pg_url):
    path = tmp_path / "bench.sqlite"
    bench_store(path, n=1)
    line = one_error_line(magbench("db", "copy", str(path), "--to", str(tmp_path / "x.db")))
    assert "not a postgresql:// URL" in line
    wrong = pg_url.rsplit("/", 1)[0] + "/no_such_db"
    line = one_error_line(magbench("db", "copy", str(path), "--to", wrong))
    assert "does not exist" in line
    line = one_error_line(magbench("db", "copy", pg_url, "--to", pg_url))
    assert "give the bench's SQLite store file" in line


def test_a_second_bench_whose_ids_are_taken_here_is_copied_with_its_digests(tmp_path, pg_url):
    # The digest holds the attempt and reading ids; a second bench's file numbers them from
    # 1 too, which the first bench's copy already holds: the copy renumbers them here and
    # keeps the bench's as origin ids, which the digest uses.
    a, b = tmp_path / "a.sqlite", tmp_path / "b.sqlite"
    bench_store(a, n=1)
    bench_store(b, n=2)
    assert magbench("db", "copy", str(a), "--to", pg_url).returncode == 0
    r = magbench("db", "copy", str(b), "--to", pg_url)
    assert r.returncode == 0, r.stderr
    assert summary(r.stdout) == (2, 0)
    with SessionStore(b, create=False) as src, PostgresStore(pg_url, create=False) as dst:
        uids = dst.session_uids()
        for sid in src.session_ids():
            new = uids[src.session(sid).uid]
            assert dst.raw_digest(new) == src.raw_digest(sid)
            assert [(t, k, d) for t, k, _, d in dst.events(new)] == [
                (t, k, d) for t, k, _, d in src.events(sid)]


def test_a_refusal_midway_writes_none_of_the_sessions(tmp_path, pg_url):
    # The second session of the bench is already in the lab database: copying both in one
    # call is refused at the second, and the first (free) is not written either.
    path = tmp_path / "bench.sqlite"
    ids = bench_store(path, n=2)
    with SessionStore(path, create=False) as src, PostgresStore(pg_url) as dst:
        dst.copy_sessions(src, [ids[1]])
        before = row_counts(pg_url)
        with pytest.raises(StoreError, match="it is already here"):
            dst.copy_sessions(src, ids)
    assert row_counts(pg_url) == before
