"""The session store on real SQLite files and a real PostgreSQL (the `store` fixture gives
each backend in turn): append-only, resumable, clear errors."""

from __future__ import annotations

import sqlite3
import subprocess
import sys

import pytest

from procedures.errors import StoreError, UnknownSessionError
from procedures.store import ReadingRow, SessionStore, Store

PLAN = [("a0", "fit", 0.0, 90.0, 0.0), ("a1", "fit", 90.0, 90.0, 0.0),
        ("v0", "verify", 45.0, 60.0, 30.0)]


def new_session(store: Store) -> int:
    return store.create_session(
        operator="tester", unit_serial="SN1", probe_model="MB-100", probe_serial="SN1",
        probe_firmware="1.0", bench_id="B1", bench={"id": "B1"}, procedure_name="p",
        procedure_text="[procedure]\nname='p'\n", plan=PLAN,
    )


def reading(i: int) -> ReadingRow:
    return ReadingRow(1000.0 + i * 0.02, i, 20 * i, (1.0 + i, 2.0, 3.0), (0.1, 0.2, 9.8), 21.5)


def test_attitude_complete_only_when_marked(store):
    sid = new_session(store)
    assert store.next_plan_index(sid) == 0
    att = store.start_attempt(sid, 0)
    ids = store.add_readings(att, [("settle", reading(0))])
    ids += store.add_readings(att, [("acquire", reading(i)) for i in range(1, 5)])
    assert store.next_plan_index(sid) == 0  # readings alone do not complete an attitude
    store.finish_attempt(att, (0.01, 89.99, 0.0), {"stable": True}, ids[1], ids[-1])
    assert store.next_plan_index(sid) == 1
    (entry, done, rows), = store.acquisition(sid)
    assert entry.key == "a0" and done.n_readings == 4 and [r.seq for r in rows] == [1, 2, 3, 4]
    # a partial attempt keeps its readings but is not part of the fit
    att2 = store.start_attempt(sid, 1)
    store.add_readings(att2, [("acquire", reading(i)) for i in range(5, 8)])
    assert len(store.acquisition(sid)) == 1
    assert store.count_readings(sid) == 8
    assert store.status(sid) == "new"


def test_nothing_is_overwritten(tmp_path):
    path = tmp_path / "s.sqlite"
    store = SessionStore(path)
    sid = new_session(store)
    att = store.start_attempt(sid, 0)
    store.add_readings(att, [("acquire", reading(1))])
    store.add_event(sid, "start", {})
    assert store.add_fit(sid, {"free": ["dip"]}, "{}", None, True, {}) == 1
    assert store.add_fit(sid, {"free": ["dip", "alpha0"]}, "{}", None, False, {}) == 2
    assert [f.options["free"] for f in store.fits(sid)] == [["dip"], ["dip", "alpha0"]]
    store.close()
    db = sqlite3.connect(path)
    for sql in ("UPDATE readings SET mx = 0", "DELETE FROM readings", "UPDATE fits SET passed=1",
                "DELETE FROM sessions", "UPDATE events SET kind='x'"):
        with pytest.raises(sqlite3.DatabaseError, match="append-only"):
            db.execute(sql)
    db.close()


def test_schema_is_versioned_and_wal(tmp_path):
    path = tmp_path / "s.sqlite"
    SessionStore(path).close()
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert [v for v, _ in db.execute("SELECT version, description FROM schema_migrations")] == [
        1, 2, 3, 5, 6]  # 4 is the lab database's own (pg_schema.PG_ONLY)
    db.execute("INSERT INTO schema_migrations VALUES (99, 'future', 'x')")
    db.commit()
    db.close()
    with pytest.raises(StoreError, match="schema version 99.*upgrade magbench"):
        SessionStore(path)


def test_digest_changes_with_any_raw_value(store):
    sid = new_session(store)
    att = store.start_attempt(sid, 0)
    store.add_readings(att, [("acquire", reading(i)) for i in range(3)])
    d1 = store.raw_digest(sid)
    assert d1 == store.raw_digest(sid) and len(d1) == 64
    store.add_fit(sid, {}, "{}", None, None, {})  # fits are not raw data
    assert store.raw_digest(sid) == d1
    store.add_readings(att, [("acquire", reading(3))])
    assert store.raw_digest(sid) != d1


def test_unknown_session(store):
    new_session(store)
    with pytest.raises(UnknownSessionError, match="no session '42'"):
        store.resolve("42")
    uid = store.session(1).uid
    assert store.resolve(uid[:8]) == 1


def test_a_uid_prefix_of_digits_only_still_finds_its_session(store):
    # uids are hex: about one in 40 starts with eight decimal digits.
    digit_prefixed: list[tuple[int, str]] = []
    for _ in range(3000):  # P(none of 3000) ~ 1e-31
        sid = new_session(store)
        uid = store.session(sid).uid
        if uid[:8].isdigit():
            digit_prefixed.append((sid, uid))
            if len(digit_prefixed) >= 2 and sid >= 7:
                break
    assert digit_prefixed
    for sid, uid in digit_prefixed:
        assert store.resolve(uid[:8]) == sid
    assert store.resolve("7") == 7  # a short number is still an id


def test_corrupted_file_is_one_clear_error(tmp_path):
    path = tmp_path / "bad.sqlite"
    path.write_bytes(b"this is not sqlite at all" * 100)
    with pytest.raises(StoreError, match="bad.sqlite is corrupted or not a magbench database"):
        SessionStore(path)


def test_foreign_sqlite_file_is_refused(tmp_path):
    path = tmp_path / "other.sqlite"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE t (x)")
    db.commit()
    db.close()
    with pytest.raises(StoreError, match="not a magbench session store"):
        SessionStore(path)


def test_locked_store_is_one_clear_error(tmp_path):
    path = tmp_path / "s.sqlite"
    store = SessionStore(path)
    sid = new_session(store)
    # another process holds the write lock
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sqlite3,sys,time; db=sqlite3.connect(sys.argv[1], isolation_level=None);"
         "db.execute('BEGIN IMMEDIATE'); print('locked', flush=True); time.sleep(30)", str(path)],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        locked = SessionStore(path, timeout=0.2)
        assert locked.next_plan_index(sid) == 0  # readers are not blocked (WAL)
        with pytest.raises(StoreError, match="is locked by another process"):
            locked.start_attempt(sid, 0)
    finally:
        holder.kill()
        holder.wait()
