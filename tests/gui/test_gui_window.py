"""The main window driven by clicks against the real simulators (Modbus TCP + probe pty).

Every test starts the simulators in-process through the Devices menu's code path, runs
the real engine and store (an SQLite file in tmp_path), and must leave no thread behind
(see conftest.py). The procedure is a fast copy of the built-in quick-12 (16 attitudes,
10 readings each at 100/s) on a simulated table 30x faster than the reference profile.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
from pathlib import Path
from typing import Any

import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QDialog

from app.gui.main_window import MainWindow
from app.gui.results_panel import ResultsPanel
from app.gui.services import GuiServices
from drivers.profiles import reference_profile
from procedures import simbench
from procedures.analysis import DEFAULT_ROBUST
from procedures.bench import SIM_BENCH_TOML, sim_bench
from procedures.simbench import SimOptions
from procedures.store import SessionStore

FAST = Path(__file__).with_name("fast-16.toml")
UNIT = "SN-GUI-7"
RUN_TIMEOUT_MS = 90_000


@pytest.fixture
def window(qtbot: Any, tmp_path: Path) -> Any:
    services = GuiServices(
        db_path=tmp_path / "sessions.sqlite",
        certificate_dir=tmp_path / "certificates",
        sim_options=SimOptions(speed_scale=30.0),
        open_files=False,
        procedure_files=(FAST,),
    )
    w = MainWindow(services, sim=True)
    # pytest-qt closes its widgets before fixtures tear down: stop the run first, or a
    # test failing mid-run would close the window into its "abort the run?" question,
    # a modal dialog nobody answers offscreen: the run then hangs, past pytest-timeout.
    qtbot.addWidget(w, before_close_func=_stop_everything)
    w.show()
    yield w


def _stop_everything(w: MainWindow) -> None:
    w.confirm = lambda *a: True  # type: ignore[method-assign]
    w.shutdown()


def connect(qtbot: Any, w: MainWindow, unit: str = UNIT) -> None:
    qtbot.keyClicks(w.unit, unit)
    qtbot.keyClicks(w.operator, "A. Trainee")
    qtbot.mouseClick(w.connect_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.devices is not None or bool(w.errors_shown), timeout=20_000)
    assert w.devices is not None, w.errors_shown
    assert UNIT in w.lights.identity.text() or unit in w.lights.identity.text()


def start(qtbot: Any, w: MainWindow) -> None:
    w.procedure.setCurrentIndex(w.procedure.findData(str(FAST)))
    qtbot.waitUntil(w.start_button.isEnabled, timeout=5000)
    qtbot.mouseClick(w.start_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.running() or bool(w.errors_shown), timeout=10_000)
    assert w.running(), w.errors_shown


def done_rows(w: MainWindow) -> int:
    return w.table_model.count("done")


def wait_finished(qtbot: Any, w: MainWindow) -> dict[str, Any]:
    qtbot.waitUntil(lambda: w.last_outcome is not None and not w.running(), timeout=RUN_TIMEOUT_MS)
    assert w.last_outcome is not None
    return w.last_outcome


def store_of(w: MainWindow) -> SessionStore:
    return w.services.store


def test_full_calibration_by_clicks_to_certificate(
    qtbot: Any, window: MainWindow, tmp_path: Path
) -> None:
    w = window
    connect(qtbot, w)
    start(qtbot, w)
    assert w.abort_button.isEnabled() and not w.start_button.isEnabled()
    # the table fills while the run goes on, and the live plot receives readings
    qtbot.waitUntil(lambda: done_rows(w) >= 3, timeout=RUN_TIMEOUT_MS)
    assert w.running()
    assert "step" in w.progress.text() and w.progress.value() >= 3
    qtbot.waitUntil(lambda: len(w.plot.ring) > 50, timeout=5000)
    out = wait_finished(qtbot, w)
    assert out["status"] == "completed", out
    sid = out["session_id"]
    # every planned attitude shown done, with its actual attitude and readings
    rows = w.table_model.rows
    assert len(rows) == 16 and all(r.state == "done" for r in rows)
    assert all(r.n_readings == 10 and r.actual is not None for r in rows)
    assert all(r.settle.startswith("stable") for r in rows)
    store = store_of(w)
    assert len(store.done(sid)) == 16
    # results: verdict, parameters with k=2 uncertainties, azimuth before/after
    assert w.tabs.currentWidget() is w.results
    assert w.results.verdict.text() == "PASS"
    s = w.results.summary
    assert s is not None and s.revision == 1
    names = {(p.triad, p.name) for p in s.parameters}
    assert ("magnetometer", "misalignment_xy") in names
    assert all(
        p.u_k2 is not None and p.u_k2 > 0
        for p in s.parameters
        if p.triad != "bench" or "(given)" not in p.name
    )
    assert len(s.az_after_deg) == 4  # the held-out attitudes
    rms = lambda x: (sum(v * v for v in x) / len(x)) ** 0.5  # noqa: E731
    assert rms(s.az_after_deg) < 0.3 < rms(s.az_before_deg)  # the fit fixed the azimuth
    # the sessions tab lists it as fitted and passed
    row = next(r for r in w.sessions.rows if r.id == sid)
    assert row.passed is True and row.revision == 1 and row.n_done == 16
    # certificate, by click
    assert w.results.certificate_button.isEnabled()
    qtbot.mouseClick(w.results.certificate_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: bool(w.last_certificate) or len(w.errors_shown) > 0, timeout=60_000)
    assert not w.errors_shown, w.errors_shown
    pdf = next(p for p in w.last_certificate if p.suffix == ".pdf")
    assert pdf.is_file() and pdf.parent == tmp_path / "certificates"
    text = subprocess.run(
        ["pdftotext", str(pdf), "-"], capture_output=True, text=True, check=True
    ).stdout
    assert UNIT in text and "PASS" in text.upper()
    # every number of the results table reads as the certificate writes it
    cert = json.loads(next(p for p in w.last_certificate if p.suffix == ".json").read_text())
    compared = 0
    for triad in ("magnetometer", "accelerometer"):
        for name, (value, u_k2) in _certificate_parameters(cert["results"][triad]).items():
            shown = _shown(w.results, triad, name)
            # the same rounded numbers (tolerance: a conversion's last bit, not rounding)
            assert all(math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-15)
                       for a, b in zip(shown, (value, u_k2), strict=True)), (triad, name, shown)
            compared += 1
    assert compared == 24


def _certificate_parameters(triad: dict[str, Any]) -> dict[str, tuple[float, float]]:
    """The certificate's {value, u_k2} under the fit's parameter names."""
    out = {f"sensitivity_{e['axis']}": e for e in triad["sensitivity"]}
    out |= {f"offset_{e['axis']}": e for e in triad["offset"]}
    out |= {f"misalignment_{e['name'][0]}{e['name'][-1]}": e for e in triad["misalignment_deg"]}
    return {k: (float(e["value"]), float(e["u_k2"])) for k, e in out.items()}


def _shown(panel: ResultsPanel, triad: str, name: str) -> tuple[float, float]:
    """The value and U a technician reads in the results table (numbers, units dropped)."""
    t = panel.table
    for i in range(t.rowCount()):
        if t.item(i, 0).text() == triad and t.item(i, 1).text() == name:
            return float(t.item(i, 2).text().split()[0]), float(t.item(i, 3).text().split()[0])
    raise AssertionError(f"no row {triad} {name}")


def test_pause_holds_before_the_next_move_and_resume_finishes(
    qtbot: Any, window: MainWindow
) -> None:
    w = window
    connect(qtbot, w)
    start(qtbot, w)
    qtbot.waitUntil(lambda: done_rows(w) >= 2, timeout=RUN_TIMEOUT_MS)
    qtbot.mouseClick(w.pause_button, Qt.MouseButton.LeftButton)
    assert w.resume_button.isEnabled() and not w.pause_button.isEnabled()
    assert w.abort_button.isEnabled()
    qtbot.waitUntil(lambda: w.run_state.text().startswith("paused"), timeout=20_000)
    held = done_rows(w)
    moving = [r for r in w.table_model.rows if r.state in ("moving", "settling", "recording")]
    assert not moving  # paused at a checkpoint: nothing half done
    qtbot.wait(1500)
    assert done_rows(w) == held and w.running()  # nothing moves while paused
    qtbot.mouseClick(w.resume_button, Qt.MouseButton.LeftButton)
    out = wait_finished(qtbot, w)
    assert out["status"] == "completed"
    store = store_of(w)
    sid = out["session_id"]
    # every attitude recorded exactly once; the pause and resume are in the event log
    attempts = [idx for _, idx, complete in store.attempts(sid) if complete]
    assert sorted(attempts) == list(range(16))
    kinds = [e[1] for e in store.events(sid)]
    assert "pause" in kinds and "resume" in kinds


def test_abort_stops_the_table_keeps_data_and_resume_completes(
    qtbot: Any, window: MainWindow
) -> None:
    w = window
    connect(qtbot, w)
    start(qtbot, w)
    qtbot.waitUntil(lambda: done_rows(w) >= 3, timeout=RUN_TIMEOUT_MS)
    qtbot.mouseClick(w.abort_button, Qt.MouseButton.LeftButton)
    out = wait_finished(qtbot, w)
    assert out["status"] == "aborted"
    assert "aborted" in w.run_state.text() and "resumed" in w.run_state.text()
    assert w.devices is not None
    log = [what for _, what in w.devices.sim.turntable.log.entries]
    assert any("stop" in what for what in log), log[-5:]
    sid = out["session_id"]
    store = store_of(w)
    kept = len(store.done(sid))
    assert 3 <= kept < 16 and store.count_readings(sid) >= 10 * kept
    assert store.next_plan_index(sid) is not None  # resumable
    # resume from the Sessions tab
    w.tabs.setCurrentWidget(w.sessions)
    w.sessions.refresh()
    w.sessions.select_session(sid)
    assert w.sessions.resume_button.isEnabled()
    w.last_outcome = None
    qtbot.mouseClick(w.sessions.resume_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(w.running, timeout=10_000)
    out = wait_finished(qtbot, w)
    assert out["status"] == "completed", out
    complete = [idx for _, idx, c in store.attempts(sid) if c]
    assert sorted(complete) == list(range(16))  # none replayed, none skipped
    assert w.results.verdict.text() == "PASS"


def test_emergency_stop_is_explained_and_reset_then_resume_recovers(
    qtbot: Any, window: MainWindow
) -> None:
    w = window
    connect(qtbot, w)
    start(qtbot, w)
    qtbot.waitUntil(lambda: done_rows(w) >= 2, timeout=RUN_TIMEOUT_MS)
    assert w.devices is not None
    w.devices.sim.turntable.inject("estop")
    out = wait_finished(qtbot, w)
    assert out["status"] == "failed"
    assert w.banner.isVisible()
    assert "Turntable emergency stop is active: release it, then press Reset" in w.banner.text()
    qtbot.waitUntil(lambda: w.lights.estop.state == "bad", timeout=5000)
    assert "resumable" in w.run_state.text()
    sid = out["session_id"]
    assert w.reset_button.isEnabled()
    qtbot.mouseClick(w.reset_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: not w.banner.isVisible(), timeout=10_000)
    qtbot.waitUntil(lambda: w.lights.estop.state == "off", timeout=5000)
    w.last_outcome = None
    w.resume_session(sid)
    qtbot.waitUntil(w.running, timeout=10_000)
    out = wait_finished(qtbot, w)
    assert out["status"] == "completed", out
    assert len(store_of(w).done(sid)) == 16


def test_reanalysis_stores_a_new_revision_and_compares(
    qtbot: Any, window: MainWindow, monkeypatch: Any
) -> None:
    w = window
    connect(qtbot, w)
    start(qtbot, w)
    out = wait_finished(qtbot, w)
    sid = out["session_id"]
    w.tabs.setCurrentWidget(w.sessions)
    w.sessions.select_session(sid)

    def choose(dialog: Any) -> int:  # the technician ticks "robust" and |T| free, then OK
        dialog.robust.setChecked(True)
        dialog.free_boxes["total"].setChecked(False)
        dialog.free_boxes["alpha0"].setChecked(False)
        return int(QDialog.DialogCode.Accepted)

    monkeypatch.setattr("app.gui.sessions_browser.ReanalyseDialog.exec", choose)
    qtbot.mouseClick(w.sessions.reanalyse_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: len(store_of(w).fits(sid)) == 2, timeout=30_000)
    qtbot.waitUntil(
        lambda: w.results.summary is not None and w.results.summary.revision == 2, timeout=10_000
    )
    fits = store_of(w).fits(sid)
    assert fits[0].options["free"] == ["dip", "alpha0"]
    # the GUI's "robust" is the CLI's `reanalyze --robust`: the same loss
    assert fits[1].options["free"] == ["dip"] and fits[1].options["robust"] == DEFAULT_ROBUST
    assert f"robust={DEFAULT_ROBUST}" in w.results.decision.text()
    # compare revisions 1 and 2
    w.tabs.setCurrentWidget(w.sessions)
    w.sessions.select_session(sid)
    assert w.sessions.rev_a.currentData() == 1 and w.sessions.rev_b.currentData() == 2
    qtbot.mouseClick(w.sessions.compare_button, Qt.MouseButton.LeftButton)
    table = w.sessions.compare_table
    names = [table.item(i, 0).text() for i in range(table.rowCount())]
    assert "bench alpha0" in names and "magnetometer offset_x" in names
    i = names.index("bench alpha0")
    # alpha0 was estimated in revision 1 and held at its given value in revision 2
    assert table.item(i, 1).text() != "—" and table.item(i, 2).text() != "—"


@pytest.fixture
def hardware_window(qtbot: Any, tmp_path: Path) -> Any:
    """The window in bench-hardware mode, its bench file's profiles pointing at simulators
    started apart from the window (a probe that is unit UNIT whatever is typed)."""
    sim = simbench.start(UNIT, sim_bench(), SimOptions(speed_scale=30.0))
    try:
        tt = Path(reference_profile("turntable-tcp")).read_text(encoding="utf-8")
        (tmp_path / "table.toml").write_text(
            re.sub(r"(?m)^port = \d+", f"port = {sim.turntable_profile.port}", tt),
            encoding="utf-8")
        pr = Path(reference_profile("probe-ascii")).read_text(encoding="utf-8")
        (tmp_path / "probe.toml").write_text(
            re.sub(r'(?m)^port = "[^"]*"', f'port = "{sim.probe_path}"', pr), encoding="utf-8")
        bench = SIM_BENCH_TOML.replace("[turntable]\n", '[turntable]\nprofile = "table.toml"\n')
        (tmp_path / "bench.toml").write_text(
            bench + '\n[probe]\nprofile = "probe.toml"\n', encoding="utf-8")
        services = GuiServices(
            db_path=tmp_path / "sessions.sqlite", bench_path=tmp_path / "bench.toml",
            open_files=False, procedure_files=(FAST,))
        w = MainWindow(services, sim=False)
        qtbot.addWidget(w, before_close_func=_stop_everything)
        w.show()
        yield w
    finally:
        sim.stop()


def test_wrong_serial_is_refused_before_anything_is_recorded(
    qtbot: Any, hardware_window: MainWindow
) -> None:
    w = hardware_window
    assert w.mode.currentData() == "bench"
    connect(qtbot, w)
    w.unit.clear()
    qtbot.keyClicks(w.unit, "SN-OTHER")
    w.procedure.setCurrentIndex(w.procedure.findData(str(FAST)))
    qtbot.mouseClick(w.start_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: bool(w.errors_shown), timeout=10_000)
    assert not w.running()
    assert "not the unit entered" in w.banner.text() and UNIT in w.banner.text()
    assert store_of(w).session_ids() == []


def test_closing_during_a_run_asks_then_stops_the_table(qtbot: Any, window: MainWindow) -> None:
    w = window
    connect(qtbot, w)
    start(qtbot, w)
    qtbot.waitUntil(lambda: done_rows(w) >= 2, timeout=RUN_TIMEOUT_MS)
    asked: list[str] = []

    def say_no(title: str, text: str) -> bool:
        asked.append(text)
        return False

    w.confirm = say_no  # type: ignore[method-assign]
    w.close()
    assert asked and w.isVisible() and w.running()  # "No": nothing happens
    w.confirm = lambda *a: True  # type: ignore[method-assign]
    assert w.devices is not None
    sim = w.devices.sim
    w.close()
    qtbot.waitUntil(lambda: not w.isVisible(), timeout=30_000)
    assert w.last_outcome is not None and w.last_outcome["status"] == "aborted"
    assert any("stop" in what for _, what in sim.turntable.log.entries)
    assert w.devices is None  # drivers closed, simulators stopped
    sid = w.last_outcome["session_id"]
    with SessionStore(w.services.db_path) as store:
        assert store.next_plan_index(sid) is not None  # kept, resumable


def test_closing_on_a_signal_during_a_run_asks_nothing_and_stops_the_table(
    qtbot: Any, window: MainWindow
) -> None:
    """SIGTERM / Ctrl+C (app.gui.quit_signals) end here: nobody may be there to answer."""
    w = window
    connect(qtbot, w)
    start(qtbot, w)
    qtbot.waitUntil(lambda: done_rows(w) >= 2, timeout=RUN_TIMEOUT_MS)
    asked: list[str] = []
    w.confirm = lambda title, text: asked.append(text) or False  # type: ignore[method-assign]
    assert w.devices is not None
    sim = w.devices.sim
    w.close_without_asking()
    qtbot.waitUntil(lambda: not w.isVisible(), timeout=30_000)
    assert not asked
    assert w.last_outcome is not None and w.last_outcome["status"] == "aborted"
    assert any("stop" in what for _, what in sim.turntable.log.entries)
    assert w.devices is None
    with SessionStore(w.services.db_path) as store:
        assert store.next_plan_index(w.last_outcome["session_id"]) is not None
