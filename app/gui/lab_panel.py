"""The Lab tab: a unit's calibration history and the control chart of one of its
quantities, for a serial typed in (procedures.history does the work; this only shows it).

Reading a unit's fits is a few store queries, quick enough for the GUI thread.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import pyqtgraph as pg
from PySide6.QtWidgets import (
    QComboBox,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QPushButton,
    QSplitter,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from procedures.control_chart import MIN_POINTS
from procedures.errors import ProceduresError
from procedures.fit_summary import verdict_word
from procedures.history import (
    VERIFICATION,
    QuantityChart,
    UnitHistory,
    check_standard_benches,
    control_charts,
    unit_history,
)

#: the history table's columns (the last three follow the chosen quantity)
COLUMNS = ("session", "date", "bench", "rev", "verdict", "az RMS (deg)", "az max (deg)",
           "value", "U (k=2)", "drift", "drift U", "significant")


class LabPanel(QWidget):
    """History table and control chart of a unit; `store()` gives the current store."""

    def __init__(self, store: Callable[[], Any], parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self._store = store
        self.history: UnitHistory | None = None
        self.charts: dict[str, QuantityChart] = {}
        outer = QVBoxLayout(self)
        row = QHBoxLayout()
        row.addWidget(QLabel("Unit serial:"))
        self.serial = QLineEdit()
        self.serial.setPlaceholderText("e.g. SN-000123")
        row.addWidget(self.serial, 1)
        self.show_button = QPushButton("Show history")
        row.addWidget(self.show_button)
        row.addWidget(QLabel("Quantity:"))
        self.quantity = QComboBox()
        self.quantity.setMinimumWidth(200)
        row.addWidget(self.quantity)
        outer.addLayout(row)
        self.status = QLabel("Type a unit's serial to see its calibrations across benches.")
        self.status.setWordWrap(True)
        outer.addWidget(self.status)
        split = QSplitter()
        self.table = QTableWidget(0, len(COLUMNS))
        self.table.setHorizontalHeaderLabels(list(COLUMNS))
        self.table.horizontalHeader().setSectionResizeMode(
            QHeaderView.ResizeMode.ResizeToContents)
        self.table.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        split.addWidget(self.table)
        self.plot = pg.PlotWidget()
        self.plot.setBackground("w")
        self.plot.showGrid(x=True, y=True, alpha=0.3)
        self.plot.setLabel("bottom", "calibration (in time order)")
        split.addWidget(self.plot)
        outer.addWidget(split, 1)
        self.flagged: list[int] = []  # sessions out of control on the chart shown
        self.show_button.clicked.connect(self.show_unit)
        self.serial.returnPressed.connect(self.show_unit)
        self.quantity.currentTextChanged.connect(self._show_quantity)

    def show_unit(self) -> None:
        """Load the typed serial's history and charts."""
        serial = self.serial.text().strip()
        self.history, self.charts = None, {}
        self.quantity.blockSignals(True)
        self.quantity.clear()
        self.quantity.blockSignals(False)
        self.table.setRowCount(0)
        self._clear_plot()
        if not serial:
            self.status.setText("Type a unit's serial first.")
            return
        store = self._store()
        try:
            h = unit_history(store, serial)
            benches = check_standard_benches(store, serial)
        except ProceduresError as exc:
            self.status.setText(str(exc))
            return
        self.history = h
        words = [f"Unit {serial}: {len(h.calibrations)} calibration(s) in {h.n_sessions} "
                 f"session(s); {sum(d.significant for d in h.drifts)} significant drift(s)."]
        if benches:
            words.append(f"It is the check standard of bench {', '.join(benches)}.")
        try:
            self.charts = {q.quantity: q for q in control_charts(h)}
        except ProceduresError:
            words.append(f"A control chart needs at least {MIN_POINTS} calibrations.")
        self.status.setText(" ".join(words))
        names = h.parameter_names() + [n for n, _ in VERIFICATION]
        self.quantity.addItems(names)  # shows the first, through _show_quantity
        if not names:
            self._fill_table("")

    def _show_quantity(self, name: str) -> None:
        self._fill_table(name)
        self._draw(self.charts.get(name))

    def _fill_table(self, name: str) -> None:
        h = self.history
        if h is None:
            return
        drift = {d.to_session: d for d in h.drifts if d.name == name}
        self.table.setRowCount(len(h.calibrations))
        for r, c in enumerate(h.calibrations):
            p = c.parameters.get(name)
            d = drift.get(c.session_id)
            value = p.value if p else c.verification.get(name, math.nan)
            cells = [str(c.session_id), c.date, c.bench_id, str(c.revision),
                     verdict_word(c.passed), _g(c.verification["azimuth_rms_after"]),
                     _g(c.verification["azimuth_max_after"]), _g(value),
                     _g(p.expanded) if p else "", f"{d.diff:+.4g}" if d else "",
                     _g(d.expanded) if d else "", ("yes" if d.significant else "no") if d else ""]
            for col, text in enumerate(cells):
                self.table.setItem(r, col, QTableWidgetItem(text))

    def _clear_plot(self) -> None:
        self.plot.clear()
        self.flagged = []
        self.plot.setTitle("")

    def _draw(self, q: QuantityChart | None) -> None:
        self._clear_plot()
        if q is None:
            return
        xs = list(range(len(q.chart.values)))
        lim = q.chart.limits
        self.plot.plot(xs, list(q.chart.values), pen=pg.mkPen("#1f5fa8", width=2),
                       symbol="o", symbolSize=7, symbolBrush="#1f5fa8")
        self.plot.addItem(pg.InfiniteLine(lim.mean, angle=0, pen=pg.mkPen("k", width=1)))
        for k, style in ((1, 3), (2, 2), (3, 1)):  # dotted, dashed, solid (Qt pen styles)
            for sign in (-1, 1):
                self.plot.addItem(pg.InfiniteLine(
                    lim.line(sign * k), angle=0,
                    pen=pg.mkPen("#b03030", width=1, style=_pen_style(style))))
        bad = q.chart.out_of_control
        self.flagged = [q.calibrations[i].session_id for i in bad]
        if bad:
            self.plot.plot(bad, [q.chart.values[i] for i in bad], pen=None, symbol="o",
                           symbolSize=14, symbolBrush=None, symbolPen=pg.mkPen("r", width=2))
        out = ("in control" if not bad else
               "out of control: " + ", ".join(f"session {s}" for s in self.flagged))
        self.plot.setTitle(f"{q.quantity} ({q.unit}): mean {lim.mean:.6g}, "
                           f"sigma {lim.sigma:.3g}; {out}")


def _g(x: float) -> str:
    return "" if not math.isfinite(x) else f"{x:.6g}"


def _pen_style(n: int) -> Any:
    from PySide6.QtCore import Qt

    return {1: Qt.PenStyle.SolidLine, 2: Qt.PenStyle.DashLine, 3: Qt.PenStyle.DotLine}[n]
