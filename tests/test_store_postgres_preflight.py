"""The pre-flight of a new lab database (an empty PostgreSQL database that the first run
migrates) on a real server: a role that may not CREATE the magbench tables there is named in
one line by `store_check` and by `magbench check` (exit 2, nothing moved, nothing created);
a role that may create them, or the owner, passes."""

from __future__ import annotations

import psycopg
import pytest

from tests.test_store_postgres import with_password


def _maker(pg_url: str) -> tuple[str, str]:
    """A login role of this test's (empty) database that may not create tables in it
    (PostgreSQL 15 grants CREATE on schema public to its owner only); (role, its URL)."""
    role = f"new_{pg_url.rsplit('/', 1)[1]}"
    with psycopg.connect(pg_url, autocommit=True) as conn:
        conn.execute(f"CREATE ROLE \"{role}\" LOGIN PASSWORD 'n1'")
        conn.execute(f'REVOKE CREATE ON SCHEMA public FROM PUBLIC, "{role}"')
    return role, with_password(pg_url, "n1", user=role)


def _tables(url: str) -> int:
    with psycopg.connect(url) as conn:
        row = conn.execute("SELECT count(*) FROM information_schema.tables "
                           "WHERE table_schema = 'public'").fetchone()
    assert row is not None
    return int(row[0])


def test_an_empty_database_a_role_may_not_create_in_fails_the_store_check(pg_url):
    from procedures.preflight import store_check

    role, url = _maker(pg_url)
    c = store_check(url)
    assert not c.ok, c
    assert f"role {role}" in c.detail and "CREATE" in c.detail, c.detail
    assert "schema public" in c.detail and "owner" in c.detail, c.detail
    assert "\n" not in c.detail and ":n1@" not in c.detail, c.detail
    assert store_check(pg_url).ok  # the owner creates them on the first run
    assert _tables(pg_url) == 0  # asking created nothing


def test_an_empty_database_a_role_may_create_in_passes_the_store_check(pg_url):
    from procedures.preflight import store_check

    role, url = _maker(pg_url)
    with psycopg.connect(pg_url, autocommit=True) as conn:
        conn.execute(f'GRANT CREATE ON SCHEMA public TO "{role}"')
    c = store_check(url)
    assert c.ok and "created on the first run" in c.detail, c
    assert _tables(pg_url) == 0


def test_check_on_an_empty_database_it_may_not_create_in_fails_that_alone(pg_url, tmp_path):
    from drivers.sim import start_simulated_bench
    from tests.sim_process import bench_file
    from tests.test_check import command_writes, lines
    from tests.test_check import magbench as magbench_env

    role, url = _maker(pg_url)
    with start_simulated_bench() as b:
        path = bench_file(tmp_path, b.server.port, b.probe_path)
        out = magbench_env("check", "--bench", str(path), "--procedure", "quick-12",
                           "--db", url, "--unit", "SIM0001")
        assert out.returncode == 2, out.stdout + out.stderr
        failed = {k: v for k, v in lines(out.stdout).items() if v.startswith("FAIL")}
        assert list(failed) == ["session store writable"], out.stdout
        assert f"role {role}" in failed["session store writable"], out.stdout
        assert "CREATE" in failed["session store writable"], out.stdout
        assert command_writes(b) == 0
    assert _tables(pg_url) == 0


def test_a_bench_role_without_usage_on_the_sequences_records_and_passes(pg_url):
    """The run's inserts draw their ids from identity columns, which need no USAGE on the
    sequences behind them: the pre-flight must not refuse such a role."""
    from procedures.preflight import store_check
    from procedures.store import ReadingRow
    from procedures.store.postgres import PostgresStore

    role = f"seq_{pg_url.rsplit('/', 1)[1]}"
    with PostgresStore(pg_url) as owner:
        owner.grant_roles(bench=role)
    with psycopg.connect(pg_url, autocommit=True) as conn:
        conn.execute(f"ALTER ROLE \"{role}\" LOGIN PASSWORD 's1'")
        conn.execute(f'REVOKE USAGE ON ALL SEQUENCES IN SCHEMA public FROM "{role}"')
    url = with_password(pg_url, "s1", user=role)
    with psycopg.connect(url, autocommit=True) as conn, \
            pytest.raises(psycopg.errors.InsufficientPrivilege):  # no USAGE left
        conn.execute("SELECT nextval(pg_get_serial_sequence('readings', 'id'))")
    assert store_check(url).ok
    with PostgresStore(url, create=False) as store:
        sid = store.create_session(
            operator="t", unit_serial="SN1", probe_model="MB", probe_serial="SN1",
            probe_firmware="1", bench_id="B1", bench={}, procedure_name="p",
            procedure_text="x", plan=[("A", "fit", 0.0, 45.0, 0.0)])
        att = store.start_attempt(sid, 0)
        ids = store.add_readings(att, [("acquire", ReadingRow(1.0, k, k, (1.0, 2.0, 3.0),
                                                             (0.0, 0.0, 9.8), 23.0))
                                       for k in range(3)])
        store.finish_attempt(att, (0.0, 45.0, 0.0), {}, ids[0], ids[-1])
        store.add_event(sid, "stop", {"status": "complete"})
        assert len(store.raw_data(sid).readings) == 3
