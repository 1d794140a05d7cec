"""The Lab tab: a serial typed in shows its calibrations across benches and the control
chart of a chosen quantity, on a real store; a mistyped serial says so in the tab."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from PySide6.QtCore import Qt

from app.gui.lab_panel import COLUMNS, LabPanel
from procedures.store.select import open_store
from tests import lab_sessions as lab


def test_history_table_and_control_chart_of_a_typed_serial(qtbot: Any, tmp_path: Path) -> None:
    store = open_store(tmp_path / "lab.sqlite")
    try:
        sids = lab.calibrations(store)
        panel = LabPanel(lambda: store)
        qtbot.addWidget(panel)
        qtbot.keyClicks(panel.serial, lab.SERIAL)
        qtbot.mouseClick(panel.show_button, Qt.MouseButton.LeftButton)
        assert panel.table.rowCount() == len(sids)
        col = {name: i for i, name in enumerate(COLUMNS)}
        cell = [[panel.table.item(r, c).text() for c in range(len(COLUMNS))]
                for r in range(len(sids))]
        assert [int(row[col["session"]]) for row in cell] == sids
        assert [row[col["bench"]] for row in cell] == ["SIM-1", "LAB-2"] * 3
        assert "check standard of bench SIM-1, LAB-2" in panel.status.text()
        panel.quantity.setCurrentText("mag.offset_x")
        assert panel.flagged == [sids[-1]]
        assert "out of control: session" in panel.plot.getPlotItem().titleLabel.text
        cell = [[panel.table.item(r, c).text() for c in range(len(COLUMNS))]
                for r in range(len(sids))]
        assert [row[col["significant"]] for row in cell][-1] == "yes"
        assert cell[0][col["drift"]] == ""  # nothing before the first
        panel.quantity.setCurrentText("azimuth_rms_after")
        assert float(panel.table.item(0, col["value"]).text()) > 0

        panel.serial.setText("NO-SUCH-UNIT")
        qtbot.mouseClick(panel.show_button, Qt.MouseButton.LeftButton)
        assert "no session of this serial" in panel.status.text()
        assert panel.table.rowCount() == 0 and panel.flagged == []
    finally:
        store.close()


def test_too_few_calibrations_for_a_chart_say_so(qtbot: Any, tmp_path: Path) -> None:
    store = open_store(tmp_path / "lab.sqlite")
    try:
        lab.record(store, lab.unit(), seed=1)
        panel = LabPanel(lambda: store)
        qtbot.addWidget(panel)
        panel.serial.setText(lab.SERIAL)
        panel.show_unit()
        assert panel.table.rowCount() == 1
        assert "needs at least" in panel.status.text() and panel.flagged == []
    finally:
        store.close()


def test_the_main_window_has_a_lab_tab_on_its_store(qtbot: Any, tmp_path: Path) -> None:
    from app.gui.main_window import MainWindow
    from app.gui.services import GuiServices

    db = tmp_path / "sessions.sqlite"
    with open_store(db) as store:
        lab.record(store, lab.unit(), seed=1)
    services = GuiServices(db_path=db, certificate_dir=tmp_path / "certificates",
                           open_files=False)
    w = MainWindow(services, sim=True)
    qtbot.addWidget(w)
    try:
        names = [w.tabs.tabText(i) for i in range(w.tabs.count())]
        assert "Lab" in names
        w.tabs.setCurrentIndex(names.index("Lab"))
        w.lab.serial.setText(lab.SERIAL)
        w.lab.show_unit()
        assert w.lab.table.rowCount() == 1
        assert w.lab.table.item(0, COLUMNS.index("bench")).text() == "SIM-1"
    finally:
        services.close()
