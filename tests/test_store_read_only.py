"""A command that only reads never writes the session store, not even a migration: an
older-schema file is read through an upgraded private copy and stays byte for byte as it
was (an older magbench on another bench can still open it); a read-only store refuses
every write; a current WAL store is read while another process writes to it."""

from __future__ import annotations

import hashlib
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from procedures.errors import StoreError
from procedures.store import SessionStore
from procedures.store.migrations import MIGRATIONS
from procedures.store.rows import ReferenceRow, ReferenceStatusRow
from tests.test_store_cli_faults import ROOT, magbench
from tests.test_store_digest import reading, record
from tests.test_store_schema import _schema_1_store

LATEST = MIGRATIONS[-1][0]


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def file_schema(path: Path) -> int:
    """The schema version the file itself records (read through a read-only connection)."""
    db = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
    try:
        return int(db.execute("SELECT MAX(version) FROM schema_migrations").fetchone()[0])
    finally:
        db.close()


@pytest.fixture
def old(tmp_path: Path) -> Path:
    path = tmp_path / "old.sqlite"
    _schema_1_store(path)
    assert file_schema(path) == 1
    return path


def test_sessions_lists_an_old_store_without_migrating_it(old):
    before = sha256(old)
    r = magbench("sessions", "--db", str(old))
    assert r.returncode == 0, r.stderr
    rows = [line.split() for line in r.stdout.splitlines()[1:]]
    assert len(rows) == 1 and rows[0][0] == "1" and "SN1" in rows[0]
    assert f"session store {old} is schema v1 (this magbench: v{LATEST})" in r.stderr
    assert "the file is unchanged" in r.stderr
    assert sha256(old) == before
    assert file_schema(old) == 1


def test_export_of_an_old_store_leaves_it_unchanged(old, tmp_path):
    before = sha256(old)
    out = tmp_path / "r.csv"
    r = magbench("export", "1", "--csv", str(out), "--db", str(old))
    assert r.returncode == 0, r.stderr
    assert "schema v1" in r.stderr
    assert out.read_text().splitlines()[0].startswith("alpha_deg,theta_deg,phi_deg")
    assert sha256(old) == before
    assert file_schema(old) == 1


def test_a_mistake_on_an_old_store_is_still_one_line(old, tmp_path):
    # the notice is said once the command has done its work; a refusal is the one line
    r = magbench("export", "1", "--csv", str(old), "--db", str(old))
    assert r.returncode == 2, r.stderr
    assert r.stderr.splitlines() == [r.stderr.strip()], r.stderr
    assert r.stderr.startswith("magbench: error: ") and str(old) in r.stderr
    r = magbench("sessions", "99", "--db", str(old))
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.splitlines()) == 1 and "schema v1" not in r.stderr, r.stderr


def test_db_copy_reads_an_old_source_unchanged_into_a_current_database(old, pg_url):
    from procedures.store.postgres import PostgresStore

    before = sha256(old)
    r = magbench("db", "copy", str(old), "--to", pg_url)
    assert r.returncode == 0, r.stderr
    assert "schema v1" in r.stderr and "copied 1 sessions" in r.stdout
    assert sha256(old) == before
    assert file_schema(old) == 1
    with PostgresStore(pg_url, create=False) as dst:
        uids = dst.session_uids()
        assert list(uids) == ["abcdef0123"]
        assert dst.schema_version() == LATEST
        assert dst.session(uids["abcdef0123"]).unit_serial == "SN1"


def test_the_upgraded_copy_answers_every_read_and_goes_at_close(old):
    store = SessionStore(old, read_only=True)
    assert store.notice is not None and "schema v1" in store.notice
    assert store.schema_version() == 1  # the file's, not the private copy's
    assert store.session_ids() == [1]
    assert store.session(1).uid == "abcdef0123"
    assert store.plateaus(1) == [] and store.session_files(1) == []  # later tables
    assert store.reference_samples(1) == []
    copy_dir = store._copy_dir
    assert copy_dir is not None and Path(copy_dir.name).exists()
    store.close()
    assert not Path(copy_dir.name).exists()


def write_calls(store: SessionStore, sid: int, attempt: int) -> list[tuple[str, object]]:
    status = ReferenceStatusRow(1.0, None, None, 0, 0, 0, 0, 0, 0, 0)
    frame = ReferenceRow(1.0, 0, 1000, (20000.0, 0.0, 40000.0), 20.0)
    return [
        ("create_session", lambda: store.create_session(
            operator="t", unit_serial="X", probe_model="M", probe_serial="X",
            probe_firmware="1", bench_id="B", bench={}, procedure_name="p",
            procedure_text="x", plan=[("A", "fit", 0.0, 0.0, 0.0)])),
        ("add_event", lambda: store.add_event(sid, "stop", {})),
        ("start_attempt", lambda: store.start_attempt(sid, 0)),
        ("add_readings", lambda: store.add_readings(attempt, [("acquire", reading(99))])),
        ("add_reference_samples", lambda: store.add_reference_samples(sid, [frame])),
        ("add_reference_status", lambda: store.add_reference_status(sid, status)),
        ("finish_attempt", lambda: store.finish_attempt(attempt, (0, 0, 0), {}, 1, 1)),
        ("add_fit", lambda: store.add_fit(sid, {}, "{}", None, True, {})),
        ("lock_session", lambda: store.lock_session(sid).__enter__()),
    ]


@pytest.mark.parametrize("schema", ["current", "old"])
def test_a_read_only_store_refuses_every_write_in_one_line(tmp_path, old, schema):
    if schema == "current":
        path = tmp_path / "s.sqlite"
        w = SessionStore(path)
        sid = record(w)
        w.close()
    else:
        path, sid = old, 1
    before = sha256(path)
    store = SessionStore(path, read_only=True)
    attempt = 1
    for name, call in write_calls(store, sid, attempt):
        with pytest.raises(StoreError, match="opened read-only") as exc:
            call()
        assert "\n" not in str(exc.value), name
    store.close()
    assert sha256(path) == before
    assert not list(tmp_path.glob("*.lock"))


def test_a_closed_wal_store_is_read_and_its_file_not_written(tmp_path):
    path = tmp_path / "s.sqlite"
    w = SessionStore(path)
    sid = record(w)
    digest = w.raw_digest(sid)
    w.close()
    assert not Path(f"{path}-wal").exists()  # the last writer checkpointed and removed it
    before = sha256(path)
    with SessionStore(path, read_only=True) as store:
        assert store.notice is None
        assert store.raw_digest(sid) == digest
        assert store.schema_version() == LATEST
    assert sha256(path) == before
    # still a WAL store that a writer opens and records in as before
    with SessionStore(path, create=False) as again:
        assert again.add_event(sid, "stop", {}) > 0


WRITER = textwrap.dedent("""
    import sys
    from procedures.store import SessionStore
    store = SessionStore(sys.argv[1], create=False)
    db = store._db
    db.execute("BEGIN IMMEDIATE")
    db.execute("INSERT INTO events (session_id, host_time, kind, attempt_id, data_json) "
               "VALUES (1, 0, 'stop', NULL, '{}')")
    print("holding", flush=True)
    sys.stdin.readline()
    db.execute("COMMIT")
    print("committed", flush=True)
    sys.stdin.readline()
""")


def test_a_current_store_is_read_while_another_process_writes(tmp_path):
    path = tmp_path / "s.sqlite"
    w = SessionStore(path)
    sid = record(w)
    w.close()
    n = len(SessionStore(path, read_only=True).events(sid))
    writer = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], cwd=ROOT,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert writer.stdout is not None and writer.stdin is not None
        assert writer.stdout.readline().strip() == "holding"  # the write lock is held
        store = SessionStore(path, read_only=True, timeout=0.5)
        assert store.notice is None
        assert len(store.events(sid)) == n  # not blocked; the open write is not seen
        writer.stdin.write("\n")
        writer.stdin.flush()
        assert writer.stdout.readline().strip() == "committed"
        assert len(store.events(sid)) == n + 1  # the next read sees the commit
        store.close()
        writer.stdin.write("\n")
        writer.stdin.flush()
        assert writer.wait(timeout=30) == 0
    finally:
        if writer.poll() is None:
            writer.kill()
            writer.wait()


def test_a_newer_schema_is_refused_read_only_as_before(tmp_path):
    path = tmp_path / "new.sqlite"
    SessionStore(path).close()
    db = sqlite3.connect(path, isolation_level=None)
    db.execute("INSERT INTO schema_migrations VALUES (?, 'later', 'then')", (LATEST + 1,))
    db.close()
    before = sha256(path)
    with pytest.raises(StoreError, match=f"has schema version {LATEST + 1}; this magbench "
                                         f"knows up to {LATEST}"):
        SessionStore(path, read_only=True)
    assert sha256(path) == before


def test_a_read_command_on_a_missing_store_is_refused_and_creates_nothing(tmp_path):
    path = tmp_path / "none.sqlite"
    with pytest.raises(StoreError, match="does not exist"):
        SessionStore(path, read_only=True)
    assert list(tmp_path.iterdir()) == []


KILLED = textwrap.dedent("""
    import os, sys
    from procedures.store import SessionStore
    from tests.test_store_digest import record
    store = SessionStore(sys.argv[1])
    store.add_event(record(store), "stop", {})
    os._exit(0)  # killed: no close, no checkpoint; the commits are in the -wal file only
""")


def test_a_killed_writers_uncheckpointed_commits_are_read_and_nothing_written(tmp_path):
    path = tmp_path / "s.sqlite"
    subprocess.run([sys.executable, "-c", KILLED, str(path)], cwd=ROOT, check=True,
                   timeout=60)
    wal = Path(f"{path}-wal")
    assert wal.stat().st_size > 0
    Path(f"{path}-shm").unlink()  # its wal-index gone too: the reader rebuilds it
    before = (sha256(path), sha256(wal))
    with SessionStore(path, read_only=True) as store:
        assert store.session_ids() == [1]
        assert [kind for _, kind, _, _ in store.events(1)] == ["start", "stop"]
    assert (sha256(path), sha256(wal)) == before
