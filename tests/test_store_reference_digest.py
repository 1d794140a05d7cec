"""The reference magnetometer's frames in the raw-data digest, the schema upgrade to 5 and
`db copy`: a session without frames (every certificate issued so far) keeps its digest,
an altered frame changes it, an old store and an old lab database are brought to schema 5
with their data and digests intact, and a copy to PostgreSQL keeps the frames, the status
rows and the digest (a second copy adds nothing), a bench role recording them too."""

from __future__ import annotations

import dataclasses
import functools
import json
import sqlite3
import tempfile
from pathlib import Path

import psycopg
import pytest
from hypothesis import given
from hypothesis import strategies as st

from procedures.store import SessionStore, Store
from procedures.store import digest as raw_digest
from procedures.store.copy import CopyConflict, copy_store
from procedures.store.pg_roles import grant_roles
from procedures.store.pg_schema import PG_MIGRATIONS
from procedures.store.postgres import PostgresStore
from procedures.store.rows import RawData, ReferenceRow
from tests.test_certificate_thermal import V1, V1_THERMAL, restore
from tests.test_db_copy import summary
from tests.test_store_cli_faults import magbench
from tests.test_store_digest import record
from tests.test_store_postgres import with_password
from tests.test_store_reference import frame, status


def _certified(fixture: Path, tmp_path: Path) -> tuple[Path, str]:
    """A v1 certificate fixture's session store (schema 3, as magbench wrote it before
    schema 5) rebuilt in `tmp_path`, and the raw-data digest its certificate states."""
    restore(fixture, tmp_path)
    cert = json.loads((tmp_path / "TCL-000001.json").read_text())
    return tmp_path / "session.sqlite", cert["digests"]["raw_data"]


def _counts(path: Path) -> dict[str, int]:
    db = sqlite3.connect(path)
    try:
        return {t: db.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in
                ("sessions", "plan", "attempts", "attempt_done", "readings", "events", "fits",
                 "session_files", "plateaus", "plan_plateau")}
    finally:
        db.close()


def test_a_schema_3_store_is_brought_to_5_with_its_data_and_certified_digest(tmp_path):
    for fixture in (V1, V1_THERMAL):
        d = tmp_path / fixture.name
        d.mkdir()
        path, certified = _certified(fixture, d)
        before = _counts(path)
        with SessionStore(path, create=False) as store:
            assert store.schema_version() == 6
            (sid,) = store.session_ids()
            assert store.raw_digest(sid) == certified
            assert store.reference_samples(sid) == [] and store.reference_status(sid) == []
            # the upgraded file records reference frames like a new one
            store.add_reference_samples(sid, [frame(0)])
            assert store.reference_samples(sid) == [frame(0)]
            assert store.raw_digest(sid) != certified
        assert _counts(path) == before


def test_frames_enter_the_digest_and_an_altered_frame_changes_it(tmp_path):
    path = tmp_path / "s.sqlite"
    with SessionStore(path) as store:
        sid = record(store)
        without = store.raw_digest(sid)
        lines = list(store.raw_lines(sid))
        store.add_reference_status(sid, status(1_797_415_001.0, 0))
        assert store.raw_digest(sid) == without  # status rows are not raw data
        store.add_reference_samples(sid, [frame(i) for i in range(4)])
        with_frames = store.raw_digest(sid)
        # the session's other lines are unchanged, one line per frame after them
        new = list(store.raw_lines(sid))
        assert new[:len(lines)] == lines and len(new) == len(lines) + 4
        assert new[len(lines)].startswith("reference|")
    assert with_frames != without
    # tamper with one digit of one frame past the store (the trigger dropped first)
    db = sqlite3.connect(path)
    db.execute("DROP TRIGGER reference_samples_no_update")
    db.execute("UPDATE reference_samples SET fy = fy + 1e-9 WHERE seq = 1002")
    db.commit()
    db.close()
    with SessionStore(path, create=False) as store:
        assert store.raw_digest(sid) not in (with_frames, without)


_finite = st.floats(allow_nan=False, allow_infinity=False)


@given(st.lists(st.builds(
    ReferenceRow, host_time=_finite, seq=st.integers(0, 2**40), utc_ms=st.integers(0, 2**45),
    field_nt=st.tuples(_finite, _finite, _finite), temp_c=_finite), max_size=6))
def test_each_frame_is_one_line_whose_numbers_read_back_exactly(frames):
    raw = _raw_without_frames()
    base = list(raw_digest.canonical_lines(raw))
    lines = list(raw_digest.canonical_lines(dataclasses.replace(raw, reference=frames)))
    assert lines[:len(base)] == base
    back = []
    for line in lines[len(base):]:
        kind, t, seq, utc, fx, fy, fz, temp = line.split("|")
        assert kind == "reference"
        back.append(ReferenceRow(float(t), int(seq), int(utc),
                                 (float(fx), float(fy), float(fz)), float(temp)))
    assert back == frames


@functools.cache
def _raw_without_frames() -> RawData:
    """The raw data of a session as the existing helpers record one (no reference)."""
    # a file in a folder of its own: SessionStore(":memory:") would make a file of that name
    with tempfile.TemporaryDirectory() as d, SessionStore(Path(d) / "s.sqlite") as store:
        return store.raw_data(record(store))


def _copied(src: Store, dst: PostgresStore, sid: int) -> int:
    return dst.session_uids()[src.session(sid).uid]


def test_db_copy_keeps_frames_status_and_digest_and_a_second_copy_adds_nothing(
        tmp_path, pg_url):
    path = tmp_path / "bench.sqlite"
    with SessionStore(path) as store:
        plain = record(store, unit="SN-0")
        sid = record(store, unit="SN-1")
        store.add_reference_samples(sid, [frame(i) for i in range(6)])
        store.add_reference_samples(sid, [frame(3)])  # a repeated seq: kept, in place
        for i in range(3):
            store.add_reference_status(sid, status(1_797_415_001.0 + 10 * i, 10 * i,
                                                   offset=None if i == 0 else 1.5 + i))
    r = magbench("db", "copy", str(path), "--to", pg_url)
    assert r.returncode == 0, r.stderr
    assert summary(r.stdout) == (2, 0)
    with SessionStore(path, create=False) as src, PostgresStore(pg_url, create=False) as dst:
        new = _copied(src, dst, sid)
        assert dst.raw_digest(new) == src.raw_digest(sid)
        assert dst.reference_samples(new) == src.reference_samples(sid)
        assert dst.reference_status(new) == src.reference_status(sid)
        assert len(dst.reference_status(new)) == 3
        assert dst.reference_samples(_copied(src, dst, plain)) == []
        assert dst.raw_digest(_copied(src, dst, plain)) == src.raw_digest(plain)
    again = magbench("db", "copy", str(path), "--to", pg_url)
    assert again.returncode == 0, again.stderr
    assert summary(again.stdout) == (0, 2)
    with psycopg.connect(pg_url) as conn:
        counts = [conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()
                  for t in ("reference_samples", "reference_status")]
    assert counts == [(7,), (3,)]


def test_copy_of_a_frame_the_lab_holds_otherwise_is_a_conflict(tmp_path, pg_url):
    path = tmp_path / "bench.sqlite"
    with SessionStore(path) as src, PostgresStore(pg_url) as dst:
        sid = record(src)
        src.add_reference_samples(sid, [frame(0)])
        copy_store(src, dst)
        src.add_reference_samples(sid, [frame(1)])  # the bench went on recording
        with pytest.raises(CopyConflict, match="in both stores with different data"):
            copy_store(src, dst)
        assert dst.reference_samples(_copied(src, dst, sid)) == [frame(0)]


def _schema_4_database(url: str) -> None:
    """A lab database as magbench made it before schema 5 (versions 1 to 4)."""
    with psycopg.connect(url, autocommit=True) as conn, conn.transaction():
        conn.execute("CREATE TABLE schema_migrations (version INTEGER PRIMARY KEY, "
                     "description TEXT NOT NULL, applied_at TEXT NOT NULL)")
        for version, description, statements in PG_MIGRATIONS:
            if version > 4:
                break
            for stmt in statements:
                conn.execute(stmt)
            conn.execute("INSERT INTO schema_migrations VALUES (%s, %s, 'then')",
                         (version, description))


def test_a_schema_4_lab_database_is_upgraded_and_its_bench_role_records_frames(
        tmp_path, pg_url):
    _schema_4_database(pg_url)
    bench = f"bench_{pg_url.rsplit('/', 1)[1]}"
    with psycopg.connect(pg_url, autocommit=True) as conn:  # roles granted at schema 4
        with conn.transaction():
            grant_roles(conn, "test", bench, None)
        conn.execute(f"CREATE ROLE \"{bench}_1\" LOGIN PASSWORD 'b1' IN ROLE \"{bench}\"")
    # the session a bench recorded at schema 4, copied in from its file
    path, certified = _certified(V1, tmp_path)
    with SessionStore(path, create=False) as src, PostgresStore(pg_url) as dst:
        assert dst.schema_version() == 6
        copy_store(src, dst)
        old = _copied(src, dst, 1)
        assert dst.raw_digest(old) == certified
    login = with_password(pg_url, "b1", user=f"{bench}_1")
    with PostgresStore(login, create=False) as store:
        sid = record(store)
        store.add_reference_samples(sid, [frame(0), frame(1)])
        store.add_reference_status(sid, status(1_797_415_001.0, 2))
        assert store.reference_samples(sid) == [frame(0), frame(1)]
        assert store.raw_digest(old) == certified
    with psycopg.connect(login, autocommit=True) as conn:
        for sql in ("UPDATE reference_samples SET fx = 0", "DELETE FROM reference_status"):
            with pytest.raises(psycopg.errors.InsufficientPrivilege):
                conn.execute(sql)
