"""The GUI on a lab database: a practice run from the window recorded into a real
PostgreSQL (the pg_url fixture), listed and filtered in the Sessions tab with its bench,
and certified from the window with a number from the lab register in that database. A
bad URL or refused credentials stop `magbench gui` in one line before any window opens.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import psycopg
import pytest
from PySide6.QtCore import Qt

from app.gui.lab_panel import COLUMNS
from app.gui.main_window import MainWindow
from app.gui.services import GuiServices
from procedures.errors import StoreError
from procedures.simbench import SimOptions
from procedures.store.postgres import PostgresStore
from tests.gui.test_gui_window import (
    FAST,
    UNIT,
    _stop_everything,
    connect,
    start,
    wait_finished,
)
from tests.test_store_cli_faults import ROOT, one_error_line
from tests.test_store_postgres import _closed_port, with_password

PASSWORD = "magbench-test"  # the test server's password (tests/pg_cluster.py)


@pytest.fixture
def window(qtbot: Any, tmp_path: Path, pg_url: str) -> Any:
    services = GuiServices(
        db_path=pg_url,
        certificate_dir=tmp_path / "certificates",
        sim_options=SimOptions(speed_scale=30.0),
        open_files=False,
        procedure_files=(FAST,),
    )
    w = MainWindow(services, sim=True)
    qtbot.addWidget(w, before_close_func=_stop_everything)
    w.show()
    yield w


def test_a_practice_run_from_the_window_is_recorded_listed_and_certified_in_postgresql(
    qtbot: Any, window: MainWindow, tmp_path: Path, pg_url: str
) -> None:
    w = window
    shown = w.statusBar().currentMessage()
    assert "postgresql://" in shown and "lab register" in shown
    assert PASSWORD not in shown
    assert list(tmp_path.iterdir()) == []  # no file store made beside anything
    connect(qtbot, w)
    start(qtbot, w)
    # while the window records, the session is locked in the database for every process
    assert w.job is not None
    with PostgresStore(pg_url, create=False) as other:
        with pytest.raises(StoreError, match="being recorded by another magbench process"):
            with other.lock_session(w.job.session_id):
                pass
    assert w.running()  # the refusal above was during the run, not after it
    out = wait_finished(qtbot, w)
    assert out["status"] == "completed", out
    sid = out["session_id"]
    # the session and every reading are in the database, as another bench would read it
    with PostgresStore(pg_url, create=False) as store:
        assert store.session_ids() == [sid]
        info = store.session(sid)
        assert info.unit_serial == UNIT and info.simulated
        assert len(store.done(sid)) == 16
        assert store.count_readings(sid) >= 16 * 10  # 10 readings per attitude at least
        assert [f.revision for f in store.fits(sid)] == [1]
    # the Sessions tab lists it with its bench, and its filter finds it or hides it
    row = next(r for r in w.sessions.rows if r.id == sid)
    assert row.passed is True and row.n_done == 16 and row.bench
    bench_col = w.sessions.HEADERS.index("bench")
    assert w.sessions.table.item(0, bench_col).text() == row.bench
    w.sessions.filter.setText(f"{UNIT.lower()} {row.bench}")
    assert [r.id for r in w.sessions.rows] == [sid]
    w.sessions.filter.setText("no-such-unit")
    assert w.sessions.rows == [] and w.sessions.table.rowCount() == 0
    w.sessions.filter.clear()
    assert [r.id for r in w.sessions.rows] == [sid]
    # the Lab tab reads the unit's calibrations from the same database
    w.lab.serial.setText(UNIT)
    w.lab.show_unit()
    assert w.lab.table.rowCount() == 1
    assert w.lab.table.item(0, COLUMNS.index("bench")).text() == row.bench
    # a certificate by click, numbered by the lab register in the database
    qtbot.mouseClick(w.results.certificate_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: bool(w.last_certificate) or len(w.errors_shown) > 0, timeout=60_000)
    assert not w.errors_shown, w.errors_shown
    cert = json.loads(next(p for p in w.last_certificate if p.suffix == ".json").read_text())
    number = cert["certificate"]["number"]
    with psycopg.connect(pg_url) as conn:
        taken = conn.execute(
            "SELECT n.number, n.session, n.fit_revision FROM certificate_numbers n "
            "JOIN certificate_issued i ON i.number = n.number").fetchall()
    assert len(taken) == 1 and taken[0][0] == number and taken[0][2] == 1
    assert all(p.parent == tmp_path / "certificates" for p in w.last_certificate)
    assert not (tmp_path / "certificates" / "certificates.sqlite").exists()  # no file register


def _gui(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", "gui", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=60,
                          env={**os.environ, "QT_QPA_PLATFORM": "offscreen", **(env or {})})


def test_wrong_credentials_are_one_line_without_the_password_before_any_window(
    tmp_path: Path, pg_url: str
) -> None:
    line = one_error_line(_gui("--db", with_password(pg_url, "wrong")))
    assert "wrong user name or password" in line
    assert ":wrong@" not in line and "wrong@" not in line.replace("wrong user", "")


def test_an_unreachable_server_named_by_magbench_db_is_one_line() -> None:
    url = f"postgresql://magbench:{PASSWORD}@127.0.0.1:{_closed_port()}/lab"
    line = one_error_line(_gui(env={"MAGBENCH_DB": url}))
    assert "cannot reach the database server" in line and PASSWORD not in line
    assert not (Path(ROOT) / "postgresql:").exists()  # no SQLite file made of the URL


def test_a_malformed_url_is_one_line() -> None:
    line = one_error_line(_gui("--db", "postgresql://magbench:secret@/?nonsense=1"))
    assert "secret" not in line and "session store" in line
