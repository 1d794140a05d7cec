"""Results of a fit: parameters with k=2 uncertainties, residuals, azimuth error, PASS/FAIL."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from app.gui.thermal_results import ParameterCurve, TemperatureCurvesPlot
from reports import numbers


@dataclass
class ParameterRow:
    """One fitted quantity as shown: value and expanded (k=2) uncertainty in `unit`."""

    triad: str
    name: str
    value: float
    u_k2: float | None
    unit: str
    digits: int = 4  # significant digits where no uncertainty sets the rounding


@dataclass
class ResultSummary:
    """What the results panel shows, in display units (degrees, nT, m/s^2)."""

    session: str
    revision: int | None
    passed: bool | None
    decision: str
    parameters: list[ParameterRow] = field(default_factory=list)
    # residuals per reading after correction: |v3 - v3_expected|
    mag_residual_nt: list[float] = field(default_factory=list)
    acc_residual: list[float] = field(default_factory=list)
    # azimuth error per verification attitude, before and after correction (deg)
    az_before_deg: list[float] = field(default_factory=list)
    az_after_deg: list[float] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    # a thermal result: each parameter against temperature (empty at room temperature)
    curves: list[ParameterCurve] = field(default_factory=list)


def parameter_texts(p: ParameterRow) -> tuple[str, str]:
    """The value and '± (k=2)' cells, rounded as the certificate rounds them.

    reports.numbers: U to two significant digits and the value to U's decimal place; a
    quantity without U (given, not fitted) at coefficient resolution. A non-finite
    number (a failed fit) is shown as it is rather than refused.
    """
    unit = f" {p.unit}" if p.unit else ""
    if not math.isfinite(p.value) or (p.u_k2 is not None and not math.isfinite(p.u_k2)):
        u = "" if p.u_k2 is None else f"{p.u_k2:g}{unit}"
        return f"{p.value:g}{unit}", u
    if p.u_k2 is None:
        return numbers.text(numbers.coefficient(p.value)) + unit, ""
    value, u_k2 = numbers.with_uncertainty(p.value, p.u_k2)
    return numbers.text(value) + unit, numbers.text(u_k2) + unit


class AttitudeAxis(pg.AxisItem):
    """An axis of attitude numbers: ticks at whole numbers only (no 'attitude 1.5')."""

    def tickValues(self, minVal: float, maxVal: float, size: float) -> list[Any]:  # noqa: N802, N803
        levels = []
        for spacing, values in super().tickValues(minVal, maxVal, size):
            if spacing >= 1 and float(spacing).is_integer():
                levels.append((spacing, [v for v in values if float(v).is_integer()]))
        if not levels:  # zoomed in below one attitude per tick: each whole number
            lo, hi = math.ceil(minVal), math.floor(maxVal)
            levels = [(1.0, [float(v) for v in range(lo, hi + 1)])]
        return levels


def _rms(x: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x else float("nan")


class ResultsPanel(QWidget):
    """Fit summary with uncertainties, residual plot, azimuth error before/after, verdict."""

    certificate_requested = Signal()

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        outer = QVBoxLayout(self)
        head = QHBoxLayout()
        self.verdict = QLabel("no result yet")
        self.verdict.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.verdict.setMinimumWidth(140)
        self._style_verdict(None)
        self.title = QLabel("")
        self.decision = QLabel("")
        self.decision.setWordWrap(True)
        left = QVBoxLayout()
        left.addWidget(self.title)
        left.addWidget(self.decision)
        head.addWidget(self.verdict)
        head.addLayout(left, 1)
        self.certificate_button = QPushButton("Generate certificate…")
        self.certificate_button.setEnabled(False)
        self.certificate_button.clicked.connect(self.certificate_requested)
        head.addWidget(self.certificate_button)
        outer.addLayout(head)

        grid = QGridLayout()
        self.table = QTableWidget(0, 4)
        self.table.setHorizontalHeaderLabels(["triad", "parameter", "value", "± (k=2)"])
        self.table.verticalHeader().setVisible(False)
        self.table.horizontalHeader().setStretchLastSection(True)
        grid.addWidget(self.table, 0, 0, 2, 1)

        self.az_plot = pg.PlotWidget(axisItems={"bottom": AttitudeAxis("bottom")})
        self.az_plot.setBackground("w")
        # legend in the title: pyqtgraph's LegendItem costs tens of ms per item added
        self.az_plot.setTitle(
            'azimuth error per verification attitude: <span style="color:#d62728">'
            '&#9679; before</span> <span style="color:#1f77b4">&#9632; after</span>',
            color="k",
        )
        self.az_plot.setLabel("left", "azimuth error", units="°")
        self.az_plot.setLabel("bottom", "attitude")
        self.az_plot.showGrid(y=True, alpha=0.3)
        self.res_plot = pg.PlotWidget(axisItems={"bottom": AttitudeAxis("bottom")})
        self.res_plot.setBackground("w")
        self.res_plot.setTitle("magnetometer residual per verification attitude", color="k")
        self.res_plot.setLabel("left", "|residual|", units="nT")
        self.res_plot.setLabel("bottom", "attitude")
        self.res_plot.showGrid(y=True, alpha=0.3)
        grid.addWidget(self.az_plot, 0, 1)
        grid.addWidget(self.res_plot, 1, 1)
        self.temperature_plot = TemperatureCurvesPlot()
        self.temperature_plot.hide()  # shown for a thermal result
        grid.addWidget(self.temperature_plot, 0, 2, 2, 1)
        grid.setColumnStretch(0, 1)
        grid.setColumnStretch(1, 1)
        self._grid = grid
        box = QGroupBox("Fit")
        box.setLayout(grid)
        outer.addWidget(box, 1)
        self.stats = QLabel("")
        outer.addWidget(self.stats)
        self.summary: ResultSummary | None = None

    def _style_verdict(self, passed: bool | None) -> None:
        colour = {True: "#2e9d3a", False: "#d01b1b", None: "#888888"}[passed]
        self.verdict.setStyleSheet(
            f"background:{colour}; color:white; font-size:22px; font-weight:bold;"
            "padding:8px; border-radius:6px;"
        )

    def clear(self) -> None:
        """Show nothing: a new run has started."""
        self.summary = None
        self.verdict.setText("no result yet")
        self._style_verdict(None)
        self.title.setText("")
        self.decision.setText("")
        self.table.setRowCount(0)
        self.az_plot.clear()
        self.res_plot.clear()
        self.stats.setText("")
        self._show_curves([])
        self.certificate_button.setEnabled(False)

    def show_result(self, s: ResultSummary) -> None:
        """Display a fit's summary."""
        self.clear()
        self.summary = s
        verdict = {True: "PASS", False: "FAIL", None: "NOT VERIFIED"}[s.passed]
        self.verdict.setText(verdict)
        self._style_verdict(s.passed)
        rev = f", revision {s.revision}" if s.revision is not None else ""
        self.title.setText(f"<b>Session {s.session}{rev}</b>")
        self.decision.setText(s.decision + ("\n" + "\n".join(s.notes) if s.notes else ""))
        self.table.setRowCount(len(s.parameters))
        for i, p in enumerate(s.parameters):
            value, u = parameter_texts(p)
            for j, text in enumerate((p.triad, p.name, value, u)):
                item = QTableWidgetItem(text.strip())
                item.setFlags(item.flags() & ~Qt.ItemFlag.ItemIsEditable)
                self.table.setItem(i, j, item)
        self.table.resizeColumnsToContents()
        if s.az_before_deg:
            x = np.arange(1, len(s.az_before_deg) + 1)
            self.az_plot.plot(
                x, s.az_before_deg, pen=None, symbol="o", symbolBrush="#d62728", name="before"
            )
        if s.az_after_deg:
            x = np.arange(1, len(s.az_after_deg) + 1)
            self.az_plot.plot(
                x, s.az_after_deg, pen=None, symbol="s", symbolBrush="#1f77b4", name="after"
            )
        if s.mag_residual_nt:
            x = np.arange(1, len(s.mag_residual_nt) + 1)
            self.res_plot.plot(x, s.mag_residual_nt, pen=None, symbol="o", symbolBrush="#444")
        self.stats.setText(
            f"azimuth error RMS: before {_rms(s.az_before_deg):.3f}°, "
            f"after {_rms(s.az_after_deg):.3f}°   "
            f"max after: {max((abs(v) for v in s.az_after_deg), default=float('nan')):.3f}°   "
            f"magnetometer residual RMS: {_rms(s.mag_residual_nt):.1f} nT"
        )
        self._show_curves(s.curves)
        self.certificate_button.setEnabled(True)

    def _show_curves(self, curves: list[ParameterCurve]) -> None:
        """Parameters against temperature in a third column, only for a thermal result."""
        self.temperature_plot.set_curves(curves)
        self._grid.setColumnStretch(2, 1 if curves else 0)
