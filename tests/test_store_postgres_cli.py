"""A simulated calibration recorded into PostgreSQL through the CLI, end to end: run,
list, show, export and refit on the database; a bench role that may only read is refused
in one line before anything is written; `check` names the database."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import psycopg
import pytest
from cert_sessions import write_lab

from procedures.preflight import store_check
from procedures.store.postgres import PostgresStore
from tests.store_helpers import fast_procedure_text
from tests.test_store_cli_faults import ROOT, magbench, one_error_line
from tests.test_store_postgres import with_password


@pytest.fixture
def ran(tmp_path, pg_url):
    """A simulated run of the fast procedure recorded into a new database."""
    (tmp_path / "fast.toml").write_text(fast_procedure_text(readings=20))
    r = magbench("run", "--procedure", str(tmp_path / "fast.toml"), "--unit", "SN-PG",
                 "--sim", "--seed", "3", "--db", pg_url, "--quiet", timeout=240)
    assert r.returncode == 0, r.stderr
    return tmp_path, pg_url, r


def test_a_simulated_run_is_recorded_and_refitted_on_postgresql(ran):
    d, url, r = ran
    assert "PASS" in r.stdout
    listed = json.loads(magbench("sessions", "--json", "--db", url).stdout)
    assert [(s["unit"], s["status"], s["done"], s["planned"]) for s in listed] == [
        ("SN-PG", "complete", 14, 14)]
    shown = json.loads(magbench("sessions", "1", "--json", "--db", url).stdout)
    with PostgresStore(url, create=False) as store:
        assert shown["raw_sha256"] == store.raw_digest(1)
        n = store.count_readings(1)
    out = d / "out.csv"
    e = magbench("export", "1", "--csv", str(out), "--db", url)
    assert e.returncode == 0, e.stderr
    with out.open() as f:
        rows = list(csv.reader(f))
    assert 14 * 20 <= len(rows) - 1 <= n  # every acquisition reading of every attitude
    re = magbench("reanalyze", "1", "--db", url)
    assert re.returncode in (0, 1), re.stderr
    with PostgresStore(url, create=False) as store:
        assert [f.revision for f in store.fits(1)] == [1, 2]
        assert store.raw_digest(1) == shown["raw_sha256"]  # a refit changes no raw data


def test_the_store_named_by_magbench_db(ran):
    _, url, _ = ran
    env = {**os.environ, "MAGBENCH_DB": url}
    r = subprocess.run([sys.executable, "-m", "app.cli", "sessions"], capture_output=True,
                       text=True, env=env, timeout=60, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "SN-PG" in r.stdout and "complete" in r.stdout


def test_a_read_only_role_trying_to_record_is_one_line_and_writes_nothing(ran):
    d, url, _ = ran
    dbname = url.rsplit("/", 1)[1]
    role = f"ro_{dbname}"
    with psycopg.connect(url, autocommit=True) as conn:
        conn.execute(f"CREATE ROLE \"{role}\" LOGIN PASSWORD 'audit'")
        conn.execute(f'GRANT SELECT ON ALL TABLES IN SCHEMA public TO "{role}"')
        before = conn.execute("SELECT (SELECT count(*) FROM sessions), "
                              "(SELECT count(*) FROM readings)").fetchone()
    ro = with_password(url, "audit", user=role)
    r = magbench("run", "--procedure", str(d / "fast.toml"), "--unit", "SN-RO", "--sim",
                 "--db", ro, "--quiet", timeout=120)
    line = one_error_line(r)
    # refused by the pre-flight, before the table moves
    assert f"role {role} may not INSERT into sessions" in line and "audit" not in line, line
    with psycopg.connect(url) as conn:
        after = conn.execute("SELECT (SELECT count(*) FROM sessions), "
                             "(SELECT count(*) FROM readings)").fetchone()
    assert after == before


def test_the_pre_flight_store_check_names_the_database(pg_url):
    fresh = store_check(pg_url)
    assert fresh.ok and "schema created on the first run" in fresh.detail
    assert "magbench-test" not in fresh.detail  # no password in what is shown
    PostgresStore(pg_url).close()
    assert store_check(pg_url).ok
    bad = store_check(with_password(pg_url, "wrong"))
    assert not bad.ok and "wrong user name or password" in bad.detail


def test_certificate_and_verify_on_a_database_with_wrong_credentials_are_one_line(
        tmp_path, pg_url):
    PostgresStore(pg_url).close()
    lab = write_lab(tmp_path)
    cert = tmp_path / "c.json"
    for args in (["certificate", "1", "--lab", str(lab), "--out", str(tmp_path / "out")],
                 ["verify", str(cert)]):
        if args[0] == "verify":
            cert.write_text("{}")
        line = one_error_line(magbench(*args, "--db", with_password(pg_url, "wrong")))
        assert "magbench-test" not in line and ":wrong@" not in line  # no password
        if args[0] == "certificate":
            assert "wrong user name or password" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.json", "lab.toml"]
