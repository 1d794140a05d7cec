"""The PostgreSQL store on a real server: append-only in the database, the same schema
versions as SQLite, one recorder per session across processes, floats and digests exact
(a session copied from SQLite verifies the same), and every fault one line."""

from __future__ import annotations

import math
import signal
import socket
import subprocess
import sys
from pathlib import Path

import psycopg
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from procedures.errors import StoreError
from procedures.store import MIGRATIONS, ReadingRow, SessionStore
from procedures.store.pg_schema import PG_MIGRATIONS, PG_ONLY
from procedures.store.postgres import PostgresStore
from tests.test_store_cli_faults import magbench, one_error_line
from tests.test_store_digest import record

APPEND_ONLY_SQL = ("UPDATE readings SET mx = 0", "DELETE FROM readings",
                   "UPDATE fits SET passed = 1", "DELETE FROM sessions",
                   "UPDATE events SET kind = 'x'", "DELETE FROM attempt_done",
                   "UPDATE session_files SET text = ''", "TRUNCATE readings CASCADE",
                   "TRUNCATE plan CASCADE")


def test_recorded_rows_cannot_be_changed_or_deleted_through_sql(pg_url):
    with PostgresStore(pg_url) as store:
        record(store)
    with psycopg.connect(pg_url, autocommit=True) as conn:
        for sql in APPEND_ONLY_SQL:
            with pytest.raises(psycopg.Error, match="append-only table"):
                conn.execute(sql)
        n = conn.execute("SELECT count(*) FROM readings").fetchone()
    assert n == (10,)  # every reading record() wrote is still there


def test_schema_has_the_sqlite_versions_and_refuses_a_newer_one(pg_url):
    PostgresStore(pg_url).close()
    with psycopg.connect(pg_url, autocommit=True) as conn:
        rows = conn.execute("SELECT version, description FROM schema_migrations "
                            "ORDER BY version").fetchall()
        # every SQLite version, and the lab database's own (the certificate register)
        assert rows == [(v, d) for v, d, _ in PG_MIGRATIONS]
        assert set(rows) >= {(v, d) for v, d, _ in MIGRATIONS}
        assert {v for v, _ in rows} - {v for v, _, _ in MIGRATIONS} == set(PG_ONLY)
        conn.execute("INSERT INTO schema_migrations VALUES (99, 'future', 'x')")
    with pytest.raises(StoreError, match="schema version 99.*upgrade magbench"):
        PostgresStore(pg_url)
    line = one_error_line(magbench("sessions", "--db", pg_url))
    assert "schema version 99" in line and "upgrade magbench" in line
    assert "magbench-test" not in line  # the password never appears in a message


def test_a_session_copied_from_sqlite_has_the_same_digest(tmp_path, pg_url):
    src = SessionStore(tmp_path / "bench.sqlite")
    sid = record(src)
    dst = PostgresStore(pg_url)
    new = dst.copy_session(src, sid)
    assert dst.raw_digest(new) == src.raw_digest(sid)
    assert list(dst.raw_lines(new)) == list(src.raw_lines(sid))
    assert dst.readings_fingerprint(new) == src.readings_fingerprint(sid)
    assert dst.acquisition(new) == src.acquisition(sid)
    assert dst.status(new) == src.status(sid) == "complete"
    assert [f.revision for f in dst.fits(new)] == [1]
    # recording goes on after a copy: the next ids follow the copied ones
    att = dst.start_attempt(new, 0)
    assert att == 4
    # the same session again is refused, naming what clashed, and adds nothing
    with pytest.raises(StoreError, match="cannot copy session .*: it is already here") as exc:
        dst.copy_session(src, sid)
    assert "\n" not in str(exc.value)
    assert dst.session_ids() == [new]
    # another session whose attempt and reading ids are taken here (attempt 4 was just
    # recorded) is copied under new ids, digested with the ones it was recorded with
    other = record(src)
    assert src.raw_data(other).attempts[0].attempt_id == 4
    copied = dst.copy_session(src, other)
    assert list(dst.raw_lines(copied)) == list(src.raw_lines(other))
    assert dst.readings_fingerprint(copied) == src.readings_fingerprint(other)
    assert dst.session_ids() == [new, copied]


finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(values=st.lists(finite, min_size=8, max_size=8))
def test_every_float_round_trips_exactly(pg_url, values):
    with PostgresStore(pg_url) as store:
        sid = store.session_ids()[0] if store.session_ids() else record(store)
        att = store.start_attempt(sid, 0)
        row = ReadingRow(values[0], 7, 70, (values[1], values[2], values[3]),
                         (values[4], values[5], values[6]), values[7])
        (rid,) = store.add_readings(att, [("acquire", row)])
        back = next(r for r in store.raw_data(sid).readings if r.id == rid).reading
    got = [back.host_time, *back.mag, *back.acc, back.temp_c]
    # repr: bit for bit, -0.0 kept apart from 0.0 (the digest writes repr)
    assert [repr(v) for v in got] == [repr(v) for v in values]
    assert all(not math.isnan(v) for v in got)


_HOLD = ("import sys, time\nfrom procedures.api import open_store\n"
         "s = open_store(sys.argv[1], create=False)\n"
         "with s.lock_session(int(sys.argv[2])):\n"
         "    print('held', flush=True)\n    time.sleep(60)\n")


def test_a_second_recorder_of_a_session_is_refused_until_the_first_dies(pg_url):
    with PostgresStore(pg_url) as store:
        sid = record(store)
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, pg_url, str(sid)],
                              cwd=Path(__file__).resolve().parents[1],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        other = subprocess.run([sys.executable, "-c", _HOLD, pg_url, str(sid)],
                               cwd=Path(__file__).resolve().parents[1],
                               capture_output=True, text=True, timeout=60)
        assert other.returncode != 0 and "held" not in other.stdout
        assert f"StoreError: session {sid} is being recorded by another magbench process" \
            in other.stderr
        with PostgresStore(pg_url) as store, pytest.raises(StoreError) as exc:  # noqa: SIM117
            with store.lock_session(sid):
                pass
        assert "\n" not in str(exc.value) and "advisory lock" in str(exc.value)
        with PostgresStore(pg_url) as store, store.lock_session(sid + 1):
            pass  # another session is free to record
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    # a killed recorder's connection ends, and the server frees its lock
    with PostgresStore(pg_url) as store, store.lock_session(sid):
        pass


def with_password(url: str, password: str, user: str = "magbench") -> str:
    """The same database as `url` reached as `user` with `password`."""
    return f"postgresql://{user}:{password}@{url.split('@', 1)[1]}"


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_unreachable_server_wrong_password_and_missing_database_are_one_line(pg_url):
    base = pg_url.rsplit("/", 1)[0]
    host_port = base.rsplit("@", 1)[1]
    cases = {
        f"postgresql://magbench:x@127.0.0.1:{_closed_port()}/db": "cannot reach",
        with_password(pg_url, "not-the-password"): "wrong user name or password",
        f"{base}/no_such_database": "database does not exist",
        f"postgresql://magbench@{host_port}/x?sslmode=nonsense": "",
    }
    for url, said in cases.items():
        line = one_error_line(magbench("sessions", "--db", url))
        assert said in line, (url, line)
        assert "not-the-password" not in line
        with pytest.raises(StoreError):
            PostgresStore(url, connect_timeout=5)


def test_a_foreign_or_empty_database_is_refused_by_a_read_command(pg_url):
    line = one_error_line(magbench("sessions", "1", "--db", pg_url))
    assert "is an empty database, not a magbench session store" in line
    with psycopg.connect(pg_url, autocommit=True) as conn:
        conn.execute("CREATE TABLE inventory (x int)")
    line = one_error_line(magbench("sessions", "--db", pg_url))
    assert "not a magbench session store" in line
    with psycopg.connect(pg_url, autocommit=True) as conn:  # and nothing was created
        tables = conn.execute("SELECT table_name FROM information_schema.tables "
                              "WHERE table_schema = 'public'").fetchall()
    assert tables == [("inventory",)]


def test_a_read_only_role_can_list_but_not_record(pg_url):
    with PostgresStore(pg_url) as store:
        record(store)
    dbname = pg_url.rsplit("/", 1)[1]
    role = f"ro_{dbname}"  # roles belong to the cluster: one per test database
    with psycopg.connect(pg_url, autocommit=True) as conn:
        conn.execute(f'CREATE ROLE "{role}" LOGIN PASSWORD \'audit\'')
        conn.execute(f'GRANT CONNECT ON DATABASE "{dbname}" TO "{role}"')
        conn.execute(f'GRANT SELECT ON ALL TABLES IN SCHEMA public TO "{role}"')
    ro = with_password(pg_url, "audit", user=role)
    r = magbench("sessions", "--db", ro)
    assert r.returncode == 0, r.stderr
    assert "SN-1" in r.stdout
    with PostgresStore(ro) as store:
        with pytest.raises(StoreError, match="the role may not write here") as exc:
            store.add_event(1, "note", {})
        assert "\n" not in str(exc.value)
        assert len(store.events(1)) == 1  # nothing was written
