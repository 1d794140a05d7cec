"""`magbench reanalyze --all --jobs 2` (two processes computing the fits) leaves the store as
the serial pass does: the same revisions with the same verdicts and contents, stored in the
same order, a verification-only session verifying the calibration the serial pass would
have given it; on an SQLite file and on a PostgreSQL database."""

from __future__ import annotations

import json
import math
import shutil
import sqlite3
from pathlib import Path
from typing import Any

import psycopg
import pytest

from procedures.store.select import is_url, open_store
from tests.bulk_sessions import synthesise
from tests.test_store_cli_faults import magbench

# unit, fit attitudes: a verification-only session (no fit attitudes) between two
# calibrations of its unit, whose latest calibration the pass itself refits
SESSIONS = [("SN-0", 12), ("SN-0", 0), ("SN-0", 12), ("SN-1", 12)]


def _fill(db: str) -> None:
    store = open_store(db)
    try:
        for seed, (serial, n_fit) in enumerate(SESSIONS):
            synthesise(store, seed=seed, serial=serial, n_fit=n_fit, n_verify=4,
                       per_attitude=15, settle=3)
    finally:
        store.close()


def _twin(db: str, tmp_path: Path) -> str:
    """A second store holding exactly the same rows (uids and ids too)."""
    if is_url(db):
        base, name = db.rsplit("/", 1)
        with psycopg.connect(f"{base}/postgres", autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}_b" TEMPLATE "{name}"')
        return f"{base}/{name}_b"
    twin = tmp_path / "twin.sqlite"
    shutil.copy(db, twin)  # closed: the WAL was checkpointed into the file
    return str(twin)


def _fit_order(db: str) -> list[tuple[int, int]]:
    """(session, revision) of every fit row in the order the rows were stored."""
    sql = "SELECT session_id, revision FROM fits ORDER BY id"
    if is_url(db):
        with psycopg.connect(db) as conn:
            return [(int(a), int(b)) for a, b in conn.execute(sql).fetchall()]
    con = sqlite3.connect(db)
    try:
        return [(int(a), int(b)) for a, b in con.execute(sql).fetchall()]
    finally:
        con.close()


WHEN = {"created_utc", "created_at"}  # when a fit was made: the only field allowed to differ


def _close(a: Any, b: Any, path: str = "") -> None:
    """Equal structures, floats to 1e-9 relative (never their last digit), times aside."""
    if isinstance(a, float) or isinstance(b, float):
        assert isinstance(a, int | float) and isinstance(b, int | float), path
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12), (path, a, b)
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for k in a.keys() - WHEN:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, f"{path}[{i}]")
    else:
        assert a == b, (path, a, b)


@pytest.mark.slow
def test_two_processes_store_what_one_does_in_the_same_order(tmp_path, store_url):
    _fill(store_url)
    twin = _twin(store_url, tmp_path)
    serial = magbench("reanalyze", "--all", "--jobs", "1", "--db", store_url, timeout=300)
    parallel = magbench("reanalyze", "--all", "--jobs", "2", "--db", twin, timeout=300)
    assert serial.returncode == parallel.returncode, (serial.stderr, parallel.stderr)
    assert serial.returncode in (0, 1), serial.stderr
    headlines = [ln for ln in serial.stdout.splitlines() if ln.startswith("session ")]
    assert len(headlines) == len(SESSIONS)  # every session refitted, in session order
    assert headlines == [ln for ln in parallel.stdout.splitlines() if ln.startswith("session ")]
    assert _fit_order(store_url) == _fit_order(twin)
    a, b = open_store(store_url, create=False), open_store(twin, create=False)
    try:
        for sid in a.session_ids():
            fa, fb = a.fits(sid), b.fits(sid)
            assert [f.revision for f in fa] == [f.revision for f in fb] == [1, 2]
            for x, y in zip(fa, fb, strict=True):
                assert x.passed == y.passed
                _close(x.options, y.options, f"session {sid} options")
                _close(x.summary, y.summary, f"session {sid} summary")
                _close(json.loads(x.result_json), json.loads(y.result_json), f"{sid} result")
                _close(json.loads(x.verification_json or "null"),
                       json.loads(y.verification_json or "null"), f"{sid} verification")
        # the verification-only session verified the latest calibration of its unit as it
        # stood when its turn came: session 3's first revision, refitted only after it
        assert b.fits(2)[-1].options["calibration_from"]["session"] == 3
        assert b.fits(2)[-1].options["calibration_from"]["revision"] == 1
    finally:
        a.close()
        b.close()


def test_jobs_must_be_a_positive_number(tmp_path):
    r = magbench("reanalyze", "--all", "--jobs", "0", "--db", str(tmp_path / "s.sqlite"))
    assert r.returncode == 2 and "--jobs '0': a number of processes, 1 to 256" in r.stderr
    assert "Traceback" not in r.stderr and list(tmp_path.iterdir()) == []
