"""Store faults named as what they are, through the CLI in a subprocess: an empty or
missing file is never made a store by a read command, a truncated store is one line, a
session argument is not an SQL wildcard, a session is recorded by one process however the
store is reached, and a store locked mid-run is reported as locked."""

from __future__ import annotations

import contextlib
import os
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from procedures.bench import sim_bench
from procedures.simbench import SimOptions
from procedures.store import SessionStore
from tests.cert_sessions import LAB_TOML
from tests.store_helpers import fast_procedure, fast_procedure_text

ROOT = Path(__file__).resolve().parents[1]


def magbench(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def one_error_line(r: subprocess.CompletedProcess[str]) -> str:
    """The single `magbench: error:` line of a refused command (exit 2, no traceback)."""
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert len(lines) == 1 and lines[0].startswith("magbench: error: "), r.stderr
    return lines[0]


@pytest.fixture(scope="module")
def issued(tmp_path_factory):
    """A real store from a simulated CLI run, with a certificate issued from it."""
    d = tmp_path_factory.mktemp("faults")
    (d / "fast.toml").write_text(fast_procedure_text(readings=20))
    (d / "lab.toml").write_text(LAB_TOML)
    db = d / "s.sqlite"
    r = magbench("run", "--procedure", str(d / "fast.toml"), "--unit", "SN-F", "--sim",
                 "--db", str(db), "--quiet", timeout=180)
    assert r.returncode == 0, r.stderr
    r = magbench("certificate", "1", "--db", str(db), "--out", str(d / "cert"),
                 "--lab", str(d / "lab.toml"))
    assert r.returncode == 0, r.stderr
    SessionStore(db).close()  # checkpoint: the file alone holds everything
    cert = next((d / "cert").glob("*.json"))
    return d, db, cert


def read_commands(db: Path, d: Path, cert: Path) -> dict[str, list[str]]:
    return {
        "sessions 1": ["sessions", "1", "--db", str(db)],
        "export": ["export", "1", "--csv", str(d / "out.csv"), "--db", str(db)],
        "reanalyze": ["reanalyze", "1", "--db", str(db)],
        "resume": ["resume", "1", "--db", str(db)],
        "certificate": ["certificate", "1", "--db", str(db), "--out", str(d / "c2"),
                        "--lab", str(d / "lab.toml"), "--register", str(d / "reg.sqlite")],
        "verify": ["verify", str(cert), "--db", str(db)],
    }


@pytest.mark.parametrize("command", ["sessions", "sessions 1", "export", "reanalyze", "resume",
                                     "certificate", "verify"])
def test_a_read_command_never_makes_an_empty_file_a_store(issued, tmp_path, command):
    d, _, cert = issued
    db = tmp_path / "empty.sqlite"
    db.touch()
    args = {**read_commands(db, d, cert), "sessions": ["sessions", "--db", str(db)]}[command]
    line = one_error_line(magbench(*args))
    assert str(db) in line and "empty" in line, line
    assert db.stat().st_size == 0 and sorted(tmp_path.iterdir()) == [db]  # untouched


@pytest.mark.parametrize("command", ["sessions 1", "export", "reanalyze", "resume",
                                     "certificate", "verify"])
def test_a_read_command_never_creates_a_missing_store(issued, tmp_path, command):
    d, _, cert = issued
    db = tmp_path / "none.sqlite"
    line = one_error_line(magbench(*read_commands(db, d, cert)[command]))
    assert str(db) in line, line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", ["sessions", "sessions 1", "export", "reanalyze", "resume",
                                     "certificate", "verify"])
def test_a_store_cut_in_half_is_one_line(issued, tmp_path, command):
    d, db, cert = issued
    cut = tmp_path / "cut.sqlite"
    data = db.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    args = {**read_commands(cut, d, cert), "sessions": ["sessions", "--db", str(cut)]}[command]
    line = one_error_line(magbench(*args))
    assert f"session store {cut} is corrupted" in line, line


@pytest.mark.parametrize("ref", ["%%%%%%", "______", "%", "_", "1%%%%%"])
def test_a_session_argument_is_not_an_sql_wildcard(issued, ref):
    _, db, _ = issued
    line = one_error_line(magbench("sessions", ref, "--db", str(db)))
    assert line == f"magbench: error: no session {ref!r} in {db}"


def test_a_uid_prefix_still_finds_its_session(issued):
    _, db, _ = issued
    uid = SessionStore(db, create=False).session(1).uid
    r = magbench("sessions", uid[:8], "--db", str(db))
    assert r.returncode == 0 and uid in r.stdout, r.stderr


def _simulated_session(db: Path) -> int:
    proc = fast_procedure()
    store = SessionStore(db)
    sid = store.create_session(
        operator="t", unit_serial="SN-L", probe_model="MB-3", probe_serial="SN-L",
        probe_firmware="1", bench_id="SIM-1", bench=sim_bench().to_dict(),
        procedure_name=proc.name, procedure_text=proc.text,
        plan=[(a.key, a.role, *a.angles) for a in proc.attitudes], simulated=True,
        sim=SimOptions(speed_scale=20.0).to_dict())
    store.close()
    return sid


def _recorded(db: Path) -> tuple[int, int, int]:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return tuple(con.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0]  # type: ignore
                     for t in ("attempts", "readings", "events"))
    finally:
        con.close()


def test_a_session_is_recorded_by_one_process_however_the_store_is_reached(tmp_path):
    real = tmp_path / "data" / "s.sqlite"
    real.parent.mkdir()
    sid = _simulated_session(real)
    link = tmp_path / "link.sqlite"
    link.symlink_to(real)
    other_dir = tmp_path / "alias"
    other_dir.symlink_to(real.parent, target_is_directory=True)
    # a process recording the session holds its lock (through the API, as `run` does)
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sys, time\nfrom procedures.api import open_store, session_lock\n"
         "s = open_store(sys.argv[1], create=False)\n"
         "with session_lock(s, int(sys.argv[2])):\n"
         "    print('locked', flush=True); time.sleep(60)\n", str(real), str(sid)],
        cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        before = _recorded(real)
        for db in (link, other_dir / "s.sqlite", Path(os.path.relpath(real, ROOT))):
            line = one_error_line(magbench("resume", str(sid), "--db", str(db), "--quiet"))
            assert f"session {sid} is being recorded by another magbench process" in line, db
            assert _recorded(real) == before, db  # nothing recorded by the refused process
    finally:
        holder.kill()
        holder.wait()


def test_a_store_locked_mid_run_is_reported_as_locked_not_as_a_silent_probe(tmp_path):
    (tmp_path / "slow.toml").write_text(fast_procedure_text(readings=400))
    db = tmp_path / "s.sqlite"
    run = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "run", "--procedure", str(tmp_path / "slow.toml"),
         "--unit", "SN-K", "--sim", "--db", str(db), "--quiet"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 60
        while time.time() < deadline:  # wait until readings are being recorded
            if db.exists():
                with contextlib.suppress(sqlite3.Error):
                    if _recorded(db)[1] > 50:
                        break
            time.sleep(0.1)
        else:
            pytest.fail("the run recorded no readings")
        holder = sqlite3.connect(db, isolation_level=None, timeout=10)
        holder.execute("BEGIN IMMEDIATE")  # another process takes the write lock
        try:
            time.sleep(12)  # longer than the store's 5 s wait and the engine's 3 s silence
        finally:
            holder.execute("ROLLBACK")
            holder.close()
        out, err = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == 2, (out, err)
    text = out + err
    assert "no readings" not in text, text
    assert f"session store {db} is locked by another process" in text, text
    assert "resume with: magbench resume 1" in text, text
