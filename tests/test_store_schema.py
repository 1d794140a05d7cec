"""Schema 2 on real SQLite files: a schema-1 store is brought up to date with its data
intact, session files round-trip and are append-only, and opening for reading never
initialises an empty file."""

from __future__ import annotations

import hashlib
import sqlite3

import pytest

from procedures.errors import StoreError
from procedures.store import MIGRATIONS, SessionFile, SessionStore
from procedures.store.migrations import split_sql
from tests.test_store import PLAN, new_session


def _schema_1_store(path):
    """A store as magbench wrote it before schema 2 (only the first migration)."""
    db = sqlite3.connect(path, isolation_level=None)
    db.execute("CREATE TABLE schema_migrations (version INTEGER PRIMARY KEY, "
               "description TEXT NOT NULL, applied_at TEXT NOT NULL)")
    version, description, sql = MIGRATIONS[0]
    for stmt in split_sql(sql):
        db.execute(stmt)
    db.execute("INSERT INTO schema_migrations VALUES (?, ?, 'then')", (version, description))
    db.execute("INSERT INTO sessions VALUES (1, 'abcdef0123', 't', 'op', 'SN1', 'MB', 'SN1', "
               "'1', 'B1', '{}', 'p', 'x', 'sha', 0, NULL, 'v')")
    db.close()


def test_a_schema_1_store_is_migrated_and_keeps_its_sessions(tmp_path):
    path = tmp_path / "old.sqlite"
    _schema_1_store(path)
    store = SessionStore(path, create=False)
    assert store.schema_version() == MIGRATIONS[-1][0] == 6
    assert store.plateaus(1) == []  # recorded before plateaus existed
    assert store.session(1).uid == "abcdef0123"
    assert store.session_files(1) == []  # recorded before profiles were stored


def test_session_files_round_trip_and_are_append_only(tmp_path):
    path = tmp_path / "s.sqlite"
    store = SessionStore(path)
    text = "[device]\nkind = 'probe'\n# ü\n"
    f = SessionFile("probe-profile", "/lab/pr.toml", hashlib.sha256(text.encode()).hexdigest(),
                    text)
    sid = store.create_session(
        operator="t", unit_serial="SN1", probe_model="MB", probe_serial="SN1",
        probe_firmware="1", bench_id="B1", bench={}, procedure_name="p", procedure_text="x",
        plan=PLAN, files=[f])
    assert store.session_files(sid) == [f]
    assert store.session_files(new_session(store)) == []
    store.close()
    db = sqlite3.connect(path)
    for sql in ("UPDATE session_files SET text = 'x'", "DELETE FROM session_files"):
        with pytest.raises(sqlite3.DatabaseError, match="append-only"):
            db.execute(sql)


def test_reading_an_empty_sqlite_file_leaves_it_alone(tmp_path):
    path = tmp_path / "e.sqlite"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE t (x)")
    db.execute("DROP TABLE t")
    db.commit()
    db.close()
    before = path.read_bytes()
    with pytest.raises(StoreError, match="e.sqlite is an empty SQLite file"):
        SessionStore(path, create=False)
    assert path.read_bytes() == before


def test_identity_is_the_resolved_path(tmp_path, monkeypatch):
    real = tmp_path / "d" / "s.sqlite"
    real.parent.mkdir()
    SessionStore(real).close()
    (tmp_path / "l.sqlite").symlink_to(real)
    monkeypatch.chdir(tmp_path)
    ids = {SessionStore(p, create=False).identity
           for p in (real, tmp_path / "l.sqlite", "d/s.sqlite", "d/../d/s.sqlite")}
    assert ids == {str(real.resolve())}
