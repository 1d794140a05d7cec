"""What a new user meets first: the procedure the list opens on, practice mode's serial,
the rounding of the results table and the attitude numbers on the per-attitude plots."""

from __future__ import annotations

import math
from typing import Any

from PySide6.QtCore import Qt

from app.gui.main_window import MainWindow
from app.gui.results_panel import ParameterRow, ResultsPanel, ResultSummary
from procedures.procedure import describe, load_procedure
from procedures.simbench import unit_truth
from tests.gui.test_gui_window import start, wait_finished, window

__all__ = ["window"]  # the fixture, shared with the window tests


def test_the_procedure_list_opens_on_the_standard_calibration(window: MainWindow) -> None:
    name = window.procedure.currentData()
    assert name == "standard-36", window.procedure.currentText()
    assert describe(load_procedure(name))["fit"] > 0  # a calibration: it fits the probe
    assert "standard-36" in window.procedure.currentText()


def test_practice_mode_probe_carries_the_serial_the_trainee_types(
    qtbot: Any, window: MainWindow
) -> None:
    w = window
    # `magbench gui --sim` connects as the window opens, before any serial is typed
    qtbot.mouseClick(w.connect_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.devices is not None or bool(w.errors_shown), timeout=20_000)
    assert w.devices is not None, w.errors_shown
    typed = "TRAINEE-0042"
    assert typed not in w.lights.identity.text()
    qtbot.keyClicks(w.unit, typed)
    qtbot.keyClicks(w.operator, "A. Trainee")
    start(qtbot, w)  # asserts the run started: no "the probe reports serial ..." refusal
    assert not w.errors_shown, w.errors_shown
    assert f"SN {typed}" in w.lights.identity.text()
    out = wait_finished(qtbot, w)
    assert out["status"] == "completed", out
    info = w.services.store.session(out["session_id"])
    assert info.unit_serial == typed and info.probe_serial == typed
    # the simulated unit is that serial's unit, so a later resume or `export --truth` agrees
    assert info.sim is not None and info.sim["truth"] == unit_truth(typed).to_dict()


def test_practice_mode_follows_a_changed_serial_on_the_next_run(
    qtbot: Any, window: MainWindow
) -> None:
    w = window
    qtbot.keyClicks(w.unit, "FIRST-1")
    qtbot.keyClicks(w.operator, "A. Trainee")
    qtbot.mouseClick(w.connect_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.devices is not None or bool(w.errors_shown), timeout=20_000)
    assert "SN FIRST-1" in w.lights.identity.text()
    w.unit.clear()
    qtbot.keyClicks(w.unit, "SECOND-2")
    start(qtbot, w)
    w.abort_run()
    out = wait_finished(qtbot, w)
    info = w.services.store.session(out["session_id"])
    assert info.unit_serial == "SECOND-2" and info.probe_serial == "SECOND-2"


def _summary(n_attitudes: int = 4) -> ResultSummary:
    return ResultSummary(
        session="7", revision=1, passed=True, decision="Decision rule: guarded",
        parameters=[
            ParameterRow("magnetometer", "sensitivity_x", 1.0001234567, 4.15454e-05, "", 6),
            ParameterRow("magnetometer", "offset_x", 123.456789, 0.0996, "nT", 4),
            ParameterRow("magnetometer", "misalignment_xy", 0.0123456, 0.00345678, "°", 3),
            ParameterRow("bench", "total_field (given)", 50000.0, None, "nT", 6),
            ParameterRow("bench", "dip", math.nan, math.nan, "°", 5),  # a failed fit
        ],
        mag_residual_nt=[3.0 + i for i in range(n_attitudes)],
        az_before_deg=[0.5 - 0.1 * i for i in range(n_attitudes)],
        az_after_deg=[0.01 * i for i in range(n_attitudes)],
    )


def _cells(panel: ResultsPanel, name: str) -> tuple[str, str]:
    t = panel.table
    for i in range(t.rowCount()):
        if t.item(i, 1).text() == name:
            return t.item(i, 2).text(), t.item(i, 3).text()
    raise AssertionError(f"no row {name!r}")


def _significant(text: str) -> int:
    """Significant digits written in a number such as '4.2e-05' or '0.10'."""
    mantissa = text.lower().split("e")[0].lstrip("-").replace(".", "").lstrip("0")
    return len(mantissa)


def _decimals(text: str) -> int:
    """Decimal places of a number as written ('1.000123' -> 6, '4.2e-05' -> 6)."""
    mantissa, _, exp = text.lower().partition("e")
    frac = mantissa.partition(".")[2]
    return len(frac) - (int(exp) if exp else 0)


def test_results_table_rounds_as_the_certificate_does(qtbot: Any) -> None:
    panel = ResultsPanel()
    qtbot.addWidget(panel)
    panel.show_result(_summary())
    value, u = _cells(panel, "sensitivity_x")
    # U to two significant digits, the value to U's decimal place (GUM 7.2.6)
    assert _significant(u) == 2 and abs(float(u) - 4.15454e-05) < 0.5e-6, u
    assert _decimals(value) == _decimals(u) == 6, (value, u)
    assert abs(float(value) - 1.0001234567) <= 0.5e-6
    value, u = _cells(panel, "offset_x")  # 0.0996 rounds up to the next decade: 0.10
    assert u.endswith(" nT") and value.endswith(" nT")
    assert abs(float(u.split()[0]) - 0.1) < 1e-12 and _decimals(value.split()[0]) in (1, 2)
    assert abs(float(value.split()[0]) - 123.456789) <= 0.05
    value, u = _cells(panel, "misalignment_xy")
    assert _significant(u.rstrip(" °")) == 2 and value.endswith(" °")
    value, u = _cells(panel, "total_field (given)")
    assert u == "" and float(value.split()[0]) == 50000.0
    value, u = _cells(panel, "dip")  # shown, not a crash
    assert value.startswith("nan")


def _tick_labels(plot: Any) -> list[str]:
    axis = plot.getAxis("bottom")
    lo, hi = plot.getViewBox().viewRange()[0]
    labels: list[str] = []
    for spacing, values in axis.tickValues(lo, hi, axis.width()):
        labels += axis.tickStrings(values, axis.autoSIPrefixScale, spacing)
    return labels


def test_per_attitude_plots_label_whole_attitudes_only(qtbot: Any) -> None:
    panel = ResultsPanel()
    qtbot.addWidget(panel)
    panel.resize(1200, 700)
    panel.show()
    qtbot.waitExposed(panel)
    for n in (2, 4, 8, 12):
        panel.show_result(_summary(n))
        qtbot.wait(50)
        for plot in (panel.az_plot, panel.res_plot):
            labels = _tick_labels(plot)
            assert labels, f"no tick labels for {n} attitudes"
            assert all(float(s).is_integer() for s in labels), (n, labels)



def test_practice_mode_resumes_a_session_of_another_unit(qtbot: Any, window: MainWindow) -> None:
    w = window
    qtbot.keyClicks(w.unit, "RESUME-7")
    qtbot.keyClicks(w.operator, "A. Trainee")
    qtbot.mouseClick(w.connect_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.devices is not None or bool(w.errors_shown), timeout=20_000)
    start(qtbot, w)
    qtbot.waitUntil(lambda: w.table_model.count("done") >= 2, timeout=60_000)
    w.abort_run()
    sid = wait_finished(qtbot, w)["session_id"]
    # as after reopening `magbench gui --sim`: connected as the default unit, nothing typed
    w.disconnect_devices()
    w.unit.clear()
    qtbot.mouseClick(w.connect_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.devices is not None or bool(w.errors_shown), timeout=20_000)
    assert "RESUME-7" not in w.lights.identity.text()
    w.last_outcome = None
    w.sessions.refresh()
    w.resume_session(sid)
    qtbot.waitUntil(lambda: w.running() or bool(w.errors_shown), timeout=10_000)
    assert not w.errors_shown, w.errors_shown
    out = wait_finished(qtbot, w)
    assert out["status"] == "completed", out
    store = w.services.store
    assert len(store.done(sid)) == len(store.plan(sid))
