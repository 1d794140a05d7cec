"""The certificate register on both backends: `magbench certificate` and `magbench verify`
end to end on an SQLite file and on the lab's PostgreSQL database (real recorded
sessions, real server), and the lab register's numbers: unique and consecutive across
processes, append-only, a void number never reused."""

from __future__ import annotations

import json
import multiprocessing
import sqlite3
from pathlib import Path

import psycopg
import pytest
from cert_sessions import record_session, write_lab

from procedures.store.postgres import PostgresStore
from reports.errors import RegisterError
from reports.lab_register import LabRegister
from reports.register import format_number
from tests.test_store_cli_faults import magbench, one_error_line

PROCESSES = 8
PER_PROCESS = 50


def _issue(store_url: str, lab: Path, out: Path, session: str = "1"):
    return magbench("certificate", session, "--db", store_url, "--lab", str(lab),
                    "--out", str(out), timeout=300)


def _number(stdout: str) -> str:
    first = stdout.splitlines()[0]
    assert first.startswith("certificate "), stdout
    return first.split()[1].rstrip(":")


def _tamper_reading(store_url: str, delta_nt: float) -> int:
    """Change one stored reading behind magbench's back (dropping the guard as an
    administrator could); returns its id in the raw data."""
    if store_url.startswith("postgresql://"):
        with psycopg.connect(store_url, autocommit=True) as conn:
            (rid,) = conn.execute("SELECT id FROM readings ORDER BY id DESC LIMIT 1 OFFSET 2"
                                  ).fetchone()
            conn.execute("ALTER TABLE readings DISABLE TRIGGER readings_append_only")
            conn.execute("UPDATE readings SET mz = mz + %s WHERE id = %s", (delta_nt, rid))
        return int(rid)
    con = sqlite3.connect(store_url)
    (rid,) = con.execute("SELECT id FROM readings ORDER BY id DESC LIMIT 1 OFFSET 2").fetchone()
    con.execute("DROP TRIGGER readings_no_update")
    con.execute("UPDATE readings SET mz = mz + ? WHERE id = ?", (delta_nt, rid))
    con.commit()
    con.close()
    return int(rid)


def test_certificate_issue_and_verify_on_each_backend(store_url, tmp_path):
    lab = write_lab(tmp_path)
    sid = record_session(store_url, per_attitude=3, n_verify=6)
    out = tmp_path / "out"
    r = _issue(store_url, lab, out, str(sid))
    assert r.returncode == 0, r.stderr
    number = _number(r.stdout)
    assert number == "TCL-000001"
    cert = out / f"{number}.json"
    assert cert.is_file() and (out / f"{number}.pdf").read_bytes().startswith(b"%PDF")
    assert json.loads(cert.read_text())["certificate"]["number"] == number
    # the second certificate of the session takes the next number and replaces the first
    again = _issue(store_url, lab, tmp_path / "out2", str(sid))
    assert again.returncode == 0, again.stderr
    assert _number(again.stdout) == "TCL-000002"
    second = json.loads((tmp_path / "out2" / "TCL-000002.json").read_text())
    assert second["certificate"]["replaces"] == [number]

    ok = magbench("verify", str(cert), "--db", store_url)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert ok.stdout.splitlines()[0] == f"{number}: intact"
    assert f"{number} issued with this digest" in ok.stdout

    rid = _tamper_reading(store_url, 25.0)
    bad = magbench("verify", str(cert), "--db", store_url)
    assert bad.returncode == 1, bad.stdout + bad.stderr
    assert bad.stdout.splitlines()[0] == f"{number}: ALTERED"
    assert "raw data altered" in bad.stdout
    line = next(x for x in bad.stdout.splitlines() if f"reading {rid} " in x)
    assert "verify-" in line and "changed" in line


def test_a_postgresql_store_numbers_in_the_database_not_in_a_file(pg_url, tmp_path):
    lab = write_lab(tmp_path)
    sid = record_session(pg_url, per_attitude=2, n_verify=6)
    r = _issue(pg_url, lab, tmp_path / "out", str(sid))
    assert r.returncode == 0, r.stderr
    assert not list(tmp_path.glob("*.sqlite"))  # no register file appeared anywhere
    with psycopg.connect(pg_url, autocommit=True) as conn:
        rows = conn.execute("SELECT n.number, n.session, i.content_sha256 FROM "
                            "certificate_numbers n JOIN certificate_issued i USING (number)"
                            ).fetchall()
    cert = json.loads((tmp_path / "out" / "TCL-000001.json").read_text())
    assert rows == [("TCL-000001", cert["certificate"]["session"], cert["digests"]["content"])]
    # a register file is an SQLite store's: named with a PostgreSQL store, one line
    line = one_error_line(magbench("certificate", str(sid), "--db", pg_url, "--lab", str(lab),
                                   "--out", str(tmp_path / "o2"), "--register",
                                   str(tmp_path / "r.sqlite")))
    assert "lab register in its database" in line
    assert not (tmp_path / "o2").exists() and not (tmp_path / "r.sqlite").exists()
    # no lab.toml can sit next to a database: --lab is asked for
    line = one_error_line(magbench("certificate", str(sid), "--db", pg_url,
                                   "--out", str(tmp_path / "o3")))
    assert "pass --lab FILE" in line


def test_the_lab_register_tables_are_append_only(pg_url):
    PostgresStore(pg_url).close()  # migrates: the register's tables are created
    with LabRegister(pg_url, "lab") as reg:
        number = reg.reserve("TCL", "uid-1", 1)
        reg.mark_issued(number, "c" * 64, "p" * 64)
        with pytest.raises(RegisterError, match="already issued"):
            reg.mark_issued(number, "d" * 64)
        with pytest.raises(RegisterError, match="never reserved"):
            reg.mark_issued("TCL-000099", "d" * 64)
    with psycopg.connect(pg_url, autocommit=True) as conn:
        for sql in ("UPDATE certificate_numbers SET session = 'x'",
                    "DELETE FROM certificate_numbers",
                    "UPDATE certificate_issued SET content_sha256 = 'x'",
                    "DELETE FROM certificate_issued",
                    "TRUNCATE certificate_issued"):
            with pytest.raises(psycopg.Error, match="append-only"):
                conn.execute(sql)
    with LabRegister(pg_url, "lab", readonly=True) as reg:
        got = reg.issued(number)
        assert got is not None and got.content_sha256 == "c" * 64 and got.pdf_sha256 == "p" * 64
        with pytest.raises(RegisterError, match="read-only"):
            reg.reserve("TCL", "uid-2", 1)


def test_a_void_number_is_never_handed_out_again(pg_url):
    PostgresStore(pg_url).close()
    with LabRegister(pg_url, "lab") as reg:
        void = reg.reserve("TCL", "uid-1", 1)  # its certificate failed: never issued
        nxt = reg.reserve("TCL", "uid-1", 1)
        other_lab = reg.reserve("OTHER", "uid-1", 1)
    assert (void, nxt, other_lab) == ("TCL-000001", "TCL-000002", "OTHER-000001")
    with LabRegister(pg_url, "lab") as reg:  # as another bench, later
        assert reg.reserved(void) and reg.issued(void) is None
        assert reg.reserve("TCL", "uid-2", 1) == "TCL-000003"


def _take_numbers(url: str, worker: int, start, out) -> None:
    reg = LabRegister(url, "lab")
    start.wait()  # every process reserves at the same moment
    taken = []
    for i in range(PER_PROCESS):
        number = reg.reserve("TCL", f"uid-{worker}-{i}", 1)
        if i % 2 == 0:  # half issued, half left reserved: both kinds hold their number
            reg.mark_issued(number, f"{worker:032x}{i:032x}")
        taken.append(number)
    reg.close()
    out.put(taken)


def test_eight_processes_reserving_at_once_get_distinct_consecutive_numbers(pg_url):
    PostgresStore(pg_url).close()
    ctx = multiprocessing.get_context("spawn")
    start = ctx.Barrier(PROCESSES)
    out = ctx.Queue()
    procs = [ctx.Process(target=_take_numbers, args=(pg_url, w, start, out))
             for w in range(PROCESSES)]
    for p in procs:
        p.start()
    got = [out.get(timeout=240) for _ in procs]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    numbers = [n for taken in got for n in taken]
    assert len(numbers) == PROCESSES * PER_PROCESS == 400
    assert sorted(numbers) == [format_number("TCL", k) for k in range(1, 401)]
    for taken in got:  # each process saw its own numbers rise
        assert taken == sorted(taken)
    with psycopg.connect(pg_url, autocommit=True) as conn:
        seqs = [r[0] for r in conn.execute(
            "SELECT seq FROM certificate_numbers WHERE lab = 'TCL' ORDER BY seq")]
        issued = conn.execute("SELECT COUNT(*) FROM certificate_issued").fetchone()[0]
    assert seqs == list(range(1, 401))
    assert issued == PROCESSES * PER_PROCESS // 2
