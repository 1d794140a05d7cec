"""A thermal result's parameters against temperature: each parameter's polynomial over the
validity range with its k=2 band, and each plateau's own (diagnostic) fit as a point.

`parameter_curves` turns a `calibration.result.CalibrationResult` with a temperature
model into display data (degrees for misalignments, the triad's unit for offsets);
`TemperatureCurvesPlot` draws one parameter at a time, picked from a list.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QComboBox, QLabel, QVBoxLayout, QWidget

from calibration.error_model import PARAM_NAMES
from calibration.result import COVERAGE_K

#: temperatures at which a curve is evaluated across the validity range
CURVE_POINTS = 61


@dataclass(frozen=True)
class ParameterCurve:
    """One parameter of one triad against the probe's temperature (display units)."""

    triad: str
    name: str
    unit: str  # "°", the triad's unit (offsets) or "" (sensitivities)
    temps_c: list[float]
    value: list[float]
    u_k2: list[float]  # expanded (k=2) uncertainty at each of temps_c
    plateau_c: list[float] = field(default_factory=list)  # each plateau's mean temperature
    plateau_value: list[float] = field(default_factory=list)  # its fit alone
    plateau_u_k2: list[float] = field(default_factory=list)

    @property
    def label(self) -> str:
        """'magnetometer offset_x' style."""
        return f"{self.triad} {self.name}"


def _display(name: str, unit: str) -> tuple[float, str]:
    """Scale from the fit's units (rad, raw) to the shown ones, and the shown unit."""
    if name.startswith("misalignment"):
        return math.degrees(1.0), "°"
    if name.startswith("offset"):
        return 1.0, unit.replace("^2", "²")
    return 1.0, ""


def parameter_curves(result: Any, points: int = CURVE_POINTS) -> list[ParameterCurve]:
    """Every parameter's curve of a thermal result's temperature model ([] for a result
    fitted at one temperature: its model is the constant, degree-0 case)."""
    model = getattr(result, "temperature", None)
    if model is None or len(model.plateaus) < 2:
        return []
    lo, hi = model.valid_c
    temps = np.linspace(lo, hi, points) if hi > lo else np.array([lo])
    out: list[ParameterCurve] = []
    for triad_name, triad in model.triads.items():
        values = np.empty((temps.size, len(PARAM_NAMES)))
        sigmas = np.empty_like(values)
        for k, t in enumerate(temps):
            params, cov = triad.params_at(float(t))
            values[k] = params.vector()
            sigmas[k] = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        plateaus = [p for p in model.plateaus if triad_name in p.params and p.error is None]
        for i, name in enumerate(PARAM_NAMES):
            scale, unit = _display(name, triad.unit)
            out.append(
                ParameterCurve(
                    triad=triad_name,
                    name=name,
                    unit=unit,
                    temps_c=[float(t) for t in temps],
                    value=[float(v) * scale for v in values[:, i]],
                    u_k2=[COVERAGE_K * float(s) * scale for s in sigmas[:, i]],
                    plateau_c=[float(p.mean_c) for p in plateaus],
                    plateau_value=[
                        float(p.params[triad_name].vector()[i]) * scale for p in plateaus
                    ],
                    plateau_u_k2=[
                        COVERAGE_K * float(p.sigma[triad_name][i]) * scale for p in plateaus
                    ],
                )
            )
    return out


class TemperatureCurvesPlot(QWidget):
    """One parameter against temperature: the model's curve, its k=2 band, the plateaus."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        # nothing here may widen the Results tab's third column past the window: the
        # combo box and caption shrink, the title is short
        self.choice = QComboBox()
        self.choice.setSizeAdjustPolicy(
            QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon
        )
        self.choice.setMinimumContentsLength(24)
        self.choice.currentIndexChanged.connect(self._draw)
        self.caption = QLabel("")
        self.caption.setWordWrap(True)
        self.plot = pg.PlotWidget(name="parameter against temperature")
        self.plot.setBackground("w")
        self.plot.showGrid(x=True, y=True, alpha=0.3)
        self.plot.setLabel("bottom", "probe temperature", units="°C")
        self.plot.setTitle(
            '<span style="color:#1f77b4">&#9644;</span> model ± k=2 '
            '<span style="color:#d62728">&#9679;</span> plateau alone',
            color="k",
        )
        layout.addWidget(self.choice)
        layout.addWidget(self.caption)
        layout.addWidget(self.plot, 1)
        self.curves: list[ParameterCurve] = []
        # the drawn items, for tests and screenshots to read back
        self.model_curve: Any = None
        self.band: Any = None
        self.points: Any = None

    def set_curves(self, curves: list[ParameterCurve]) -> None:
        """Show these curves (the first one drawn); [] hides the widget."""
        self.curves = list(curves)
        self.choice.blockSignals(True)
        self.choice.clear()
        for c in self.curves:
            self.choice.addItem(c.label)
        self.choice.blockSignals(False)
        self.setVisible(bool(self.curves))
        self._draw()

    def select(self, label: str) -> ParameterCurve:
        """Draw the curve named `label` ('magnetometer offset_x'); it is returned."""
        i = self.choice.findText(label)
        if i < 0:
            raise KeyError(label)
        self.choice.setCurrentIndex(i)
        self._draw()
        return self.curves[i]

    def _draw(self) -> None:
        self.plot.clear()
        self.model_curve = self.band = self.points = None
        i = self.choice.currentIndex()
        if not 0 <= i < len(self.curves):
            self.caption.setText("")
            return
        c = self.curves[i]
        t = np.asarray(c.temps_c)
        v = np.asarray(c.value)
        u = np.asarray(c.u_k2)
        self.plot.setLabel("left", c.label, units=c.unit or None)
        edge = pg.mkPen("#1f77b4", width=1, style=Qt.PenStyle.DashLine)
        upper = self.plot.plot(t, v + u, pen=edge)
        lower = self.plot.plot(t, v - u, pen=edge)
        self.band = pg.FillBetweenItem(upper, lower, brush=pg.mkBrush(31, 119, 180, 50))
        self.plot.addItem(self.band)
        self.model_curve = self.plot.plot(t, v, pen=pg.mkPen("#1f77b4", width=2))
        if c.plateau_c:
            x, y = np.asarray(c.plateau_c), np.asarray(c.plateau_value)
            self.plot.addItem(
                pg.ErrorBarItem(x=x, y=y, height=2 * np.asarray(c.plateau_u_k2), beam=0.0,
                                pen=pg.mkPen("#d62728"))
            )
            self.points = self.plot.plot(x, y, pen=None, symbol="o", symbolBrush="#d62728")
        unit = f" {c.unit}" if c.unit else ""
        self.caption.setText(
            f"valid {c.temps_c[0]:.1f} to {c.temps_c[-1]:.1f} °C; "
            f"{len(c.plateau_c)} plateaus fitted alone; k=2 band ±{min(c.u_k2):.3g} to "
            f"±{max(c.u_k2):.3g}{unit}"
        )
