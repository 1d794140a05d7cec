"""The lab database's roles (`magbench db roles`) on a real server: a bench role records a
run and refits, and the server itself refuses it an UPDATE, DELETE or TRUNCATE; a viewer
role lists but cannot record (one line, nothing written); and every bad URL, credential or
schema given to `magbench run` is one line, exit 2, with nothing written anywhere."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import psycopg
import pytest

from tests.store_helpers import fast_procedure_text
from tests.test_store_cli_faults import magbench, one_error_line
from tests.test_store_postgres import with_password


def _names(url: str) -> tuple[str, str]:
    """Role names of this test's database (roles belong to the whole cluster)."""
    dbname = url.rsplit("/", 1)[1]
    return f"bench_{dbname}", f"viewer_{dbname}"


def _counts(url: str) -> tuple[int, ...]:
    with psycopg.connect(url) as conn:
        row = conn.execute("SELECT (SELECT count(*) FROM sessions), "
                           "(SELECT count(*) FROM attempts), (SELECT count(*) FROM readings), "
                           "(SELECT count(*) FROM events), (SELECT count(*) FROM fits)"
                           ).fetchone()
    assert row is not None
    return tuple(int(x) for x in row)


@pytest.fixture
def lab(tmp_path: Path, pg_url: str) -> tuple[Path, str, str, str]:
    """A lab database with its roles made by `db roles`, and a login in each."""
    bench, viewer = _names(pg_url)
    r = magbench("db", "roles", pg_url, "--bench-role", bench, "--viewer-role", viewer)
    assert r.returncode == 0, r.stderr
    assert f"bench role {bench} (made without a login)" in r.stdout, r.stdout
    assert "magbench-test" not in r.stdout  # the owner's password
    with psycopg.connect(pg_url, autocommit=True) as conn:
        conn.execute(f"CREATE ROLE \"{bench}_1\" LOGIN PASSWORD 'b1' IN ROLE \"{bench}\"")
        conn.execute(f"CREATE ROLE \"{viewer}_1\" LOGIN PASSWORD 'v1' IN ROLE \"{viewer}\"")
    (tmp_path / "fast.toml").write_text(fast_procedure_text(readings=20))
    return (tmp_path, pg_url, with_password(pg_url, "b1", user=f"{bench}_1"),
            with_password(pg_url, "v1", user=f"{viewer}_1"))


def test_a_bench_role_records_and_refits_but_the_server_refuses_it_changes(lab):
    d, owner, bench, _ = lab
    r = magbench("run", "--procedure", str(d / "fast.toml"), "--unit", "SN-B", "--sim",
                 "--seed", "5", "--db", bench, "--quiet", timeout=240)
    assert r.returncode in (0, 1), r.stderr
    listed = json.loads(magbench("sessions", "--json", "--db", bench).stdout)
    assert [(s["unit"], s["status"], s["done"]) for s in listed] == [("SN-B", "complete", 14)]
    re = magbench("reanalyze", "1", "--db", bench)  # a refit adds a revision
    assert re.returncode in (0, 1), re.stderr
    before = _counts(owner)
    assert before[4] == 2
    with psycopg.connect(bench, autocommit=True) as conn:
        for stmt in ("UPDATE readings SET mx = 0", "DELETE FROM readings",
                     "UPDATE sessions SET operator = 'x'", "DELETE FROM fits",
                     "TRUNCATE readings CASCADE", "UPDATE schema_migrations SET version = 0",
                     "CREATE TABLE mine (x int)"):
            with pytest.raises(psycopg.errors.InsufficientPrivilege):
                conn.execute(stmt)
    assert _counts(owner) == before


def test_a_viewer_role_lists_but_recording_is_one_line_and_writes_nothing(lab):
    d, owner, bench, viewer = lab
    r = magbench("run", "--procedure", str(d / "fast.toml"), "--unit", "SN-V", "--sim",
                 "--db", bench, "--quiet", timeout=240)
    assert r.returncode in (0, 1), r.stderr
    listed = magbench("sessions", "--db", viewer)
    assert listed.returncode == 0 and "SN-V" in listed.stdout, listed.stderr
    before = _counts(owner)
    for args in (["run", "--procedure", str(d / "fast.toml"), "--unit", "SN-V2", "--sim",
                  "--quiet"], ["reanalyze", "1"], ["reanalyze", "--all"]):
        line = one_error_line(magbench(*args, "--db", viewer, timeout=120))
        said = ("may not INSERT into sessions" if args[0] == "run"  # its pre-flight
                else "the role may not write here")
        assert said in line, (args, line)
        assert ":v1@" not in line  # the viewer's password
    assert _counts(owner) == before


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_every_bad_store_given_to_run_is_one_line_and_writes_nothing(tmp_path, pg_url):
    (tmp_path / "fast.toml").write_text(fast_procedure_text(readings=20))
    base = pg_url.rsplit("/", 1)[0]
    ok = magbench("run", "--procedure", str(tmp_path / "fast.toml"), "--unit", "SN-1", "--sim",
                  "--db", pg_url, "--quiet", timeout=240)
    assert ok.returncode in (0, 1), ok.stderr
    before = _counts(pg_url)
    with psycopg.connect(pg_url) as conn:
        dbs = conn.execute("SELECT count(*) FROM pg_database").fetchone()
    cases = {
        "unreachable port": (f"postgresql://magbench:x@127.0.0.1:{_closed_port()}/db",
                             "cannot reach the database server"),
        "unknown host": ("postgresql://magbench:x@no-such-host.invalid/db",
                         "cannot reach the database server"),
        "wrong database": (f"{base}/no_such_database", "the database does not exist"),
        "wrong password": (with_password(pg_url, "not-the-password"),
                           "wrong user name or password"),
        "unknown user": (with_password(pg_url, "x", user="nobody_here"),
                         "wrong user name or password"),
    }
    for what, (url, said) in cases.items():
        line = one_error_line(magbench("run", "--procedure", str(tmp_path / "fast.toml"),
                                       "--unit", "SN-2", "--sim", "--db", url, "--quiet"))
        assert said in line, (what, line)
        assert "not-the-password" not in line and "magbench-test" not in line, (what, line)
    with psycopg.connect(pg_url, autocommit=True) as conn:
        assert conn.execute("SELECT count(*) FROM pg_database").fetchone() == dbs
        conn.execute("INSERT INTO schema_migrations VALUES (99, 'future', 'x')")
    line = one_error_line(magbench("run", "--procedure", str(tmp_path / "fast.toml"),
                                   "--unit", "SN-3", "--sim", "--db", pg_url, "--quiet"))
    assert "schema version 99" in line and "upgrade magbench" in line, line
    assert _counts(pg_url) == before  # nothing written by any refused run


@pytest.mark.parametrize("args, said", [
    (["--bench-role", "Bench-1"], "--bench-role 'Bench-1': a role name is"),
    (["--viewer-role", "1x"], "--viewer-role '1x': a role name is"),
    ([], "give --bench-role NAME, --viewer-role NAME or both"),
    (["--bench-role", "same_r", "--viewer-role", "same_r"], "roles must differ"),
    (["--bench-role", "magbench"], "role magbench is the one connected"),
])
def test_bad_role_arguments_are_one_line_and_make_nothing(pg_url, args, said):
    line = one_error_line(magbench("db", "roles", pg_url, *args))
    assert said in line, line
    assert "magbench-test" not in line
    with psycopg.connect(pg_url) as conn:
        roles = conn.execute("SELECT count(*) FROM pg_roles WHERE rolname IN "
                             "('same_r', 'Bench-1', '1x')").fetchone()
    assert roles == (0,)


def test_roles_of_an_sqlite_file_or_as_a_role_that_cannot_grant_are_one_line(
        tmp_path, pg_url):
    line = one_error_line(magbench("db", "roles", str(tmp_path / "s.sqlite"),
                                   "--bench-role", "b"))
    assert "not a postgresql:// URL" in line
    assert list(tmp_path.iterdir()) == []
    bench, _ = _names(pg_url)
    assert magbench("db", "roles", pg_url, "--bench-role", bench).returncode == 0
    with psycopg.connect(pg_url, autocommit=True) as conn:
        conn.execute(f"CREATE ROLE \"{bench}_1\" LOGIN PASSWORD 'b1' IN ROLE \"{bench}\"")
    other = f"{bench}_other"
    line = one_error_line(magbench("db", "roles", with_password(pg_url, "b1", f"{bench}_1"),
                                   "--viewer-role", other))
    assert "may not make roles or grant" in line and "nothing was changed" in line, line
    with psycopg.connect(pg_url) as conn:
        assert conn.execute("SELECT count(*) FROM pg_roles WHERE rolname = %s",
                            (other,)).fetchone() == (0,)


def _older_schema(url: str) -> int:
    """Make `url` a lab database one migration behind this magbench (as an older magbench
    left it, with a bench role granted then); returns its schema version."""
    from procedures.store import pg_roles
    from procedures.store.pg_schema import PG_MIGRATIONS

    with psycopg.connect(url, autocommit=True) as conn, conn.transaction():
        conn.execute("CREATE TABLE schema_migrations (version INTEGER PRIMARY KEY, "
                     "description TEXT NOT NULL, applied_at TEXT NOT NULL)")
        for version, description, statements in PG_MIGRATIONS[:-1]:
            for stmt in statements:
                conn.execute(stmt)
            conn.execute("INSERT INTO schema_migrations VALUES (%s, %s, 'then')",
                         (version, description))
        pg_roles.grant_roles(conn, "test", _names(url)[0], None)
        conn.execute(f"CREATE ROLE \"{_names(url)[0]}_1\" LOGIN PASSWORD 'b1' "
                     f"IN ROLE \"{_names(url)[0]}\"")
    return PG_MIGRATIONS[-2][0]


def _schema_version(url: str) -> int:
    with psycopg.connect(url) as conn:
        row = conn.execute("SELECT max(version) FROM schema_migrations").fetchone()
    assert row is not None
    return int(row[0])


def test_a_bench_role_on_an_older_schema_is_told_the_owner_must_migrate(pg_url):
    older = _older_schema(pg_url)
    bench = with_password(pg_url, "b1", user=f"{_names(pg_url)[0]}_1")
    for args in (["sessions"], ["reanalyze", "--all"]):
        line = one_error_line(magbench(*args, "--db", bench))
        assert f"schema version {older}" in line, line
        assert "owner" in line and "magbench db roles" in line, line
        assert "may not write here" not in line and ":b1@" not in line, line
    assert _schema_version(pg_url) == older  # the refused role changed nothing
    # what the line says to do: the owner runs `db roles` (any command as the owner migrates)
    r = magbench("db", "roles", pg_url, "--bench-role", _names(pg_url)[0])
    assert r.returncode == 0, r.stderr
    assert _schema_version(pg_url) > older
    listed = magbench("sessions", "--db", bench)
    assert listed.returncode == 0, listed.stderr


# -- the pre-flight: a role that may not record is refused before the table moves ---------
def _login(url: str) -> str:
    return url.split("://", 1)[1].split(":", 1)[0]


def test_the_pre_flight_store_check_names_a_role_that_may_not_insert(lab):
    from procedures.preflight import store_check

    _, owner, bench, viewer = lab
    assert store_check(owner).ok and store_check(bench).ok
    c = store_check(viewer)
    assert not c.ok, c
    assert f"role {_login(viewer)}" in c.detail and "INSERT" in c.detail, c.detail
    for table in ("sessions", "readings", "events"):
        assert table in c.detail, c.detail
    assert "\n" not in c.detail and ":v1@" not in c.detail


def test_check_as_a_viewer_fails_the_store_check_alone_and_moves_nothing(lab, tmp_path):
    from drivers.sim import start_simulated_bench
    from tests.sim_process import bench_file
    from tests.test_check import command_writes, lines
    from tests.test_check import magbench as magbench_env

    _, owner, _, viewer = lab
    with start_simulated_bench() as b:
        path = bench_file(tmp_path, b.server.port, b.probe_path)
        out = magbench_env("check", "--bench", str(path), "--procedure", "quick-12",
                           "--db", viewer, "--unit", "SIM0001")
        assert out.returncode == 2, out.stdout + out.stderr
        got = lines(out.stdout)
        failed = {k: v for k, v in got.items() if v.startswith("FAIL")}
        assert list(failed) == ["session store writable"], out.stdout
        assert f"role {_login(viewer)}" in failed["session store writable"]
        assert command_writes(b) == 0


def test_run_as_a_viewer_is_refused_before_the_table_moves(lab):
    d, owner, _, viewer = lab
    before = _counts(owner)
    r = magbench("run", "--procedure", str(d / "fast.toml"), "--unit", "SN-V3", "--sim",
                 "--db", viewer, timeout=240)
    line = one_error_line(r)
    assert f"role {_login(viewer)}" in line and "INSERT" in line, line
    assert ":v1@" not in line
    assert _counts(owner) == before


def test_a_run_as_a_viewer_never_moves_the_table(lab):
    import dataclasses

    from drivers.sim import TurntableSimConfig, start_simulated_bench
    from procedures.api import run_calibration
    from procedures.bench import sim_bench
    from procedures.preflight import PreflightFailed
    from tests.store_helpers import fast_procedure

    _, owner, _, viewer = lab
    before = _counts(owner)
    with start_simulated_bench(config=TurntableSimConfig(speed_scale=20.0)) as b:
        base = sim_bench()
        bench = dataclasses.replace(
            base, turntable={**base.turntable, "host": "127.0.0.1", "port": b.server.port},
            probe={**base.probe, "port": b.probe_path})
        with pytest.raises(PreflightFailed, match=f"role {_login(viewer)} may not INSERT"):
            run_calibration(fast_procedure(), "SIM0001", bench=bench, db=viewer)
        prof = b.turntable_profile   # (connecting writes the speed limit: no motion)
        assert [w for k in ("command", "target_alpha", "target_theta", "target_phi")
                for w in b.server.writes(prof.holding[k])] == []   # no home, no move
        assert "home" not in b.turntable.log.names()
    assert _counts(owner) == before


def test_the_pre_flight_store_check_refuses_a_newer_schema(pg_url):
    from procedures.preflight import store_check
    from procedures.store.postgres import PostgresStore

    PostgresStore(pg_url).close()
    with psycopg.connect(pg_url, autocommit=True) as conn:
        conn.execute("INSERT INTO schema_migrations VALUES (99, 'future', 'x')")
    c = store_check(pg_url)
    assert not c.ok and "schema version 99" in c.detail and "upgrade magbench" in c.detail
