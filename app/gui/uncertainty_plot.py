"""The run tab's stop rule: the predicted U (k=2) of azimuth, zenith and toolface at the
held-out attitudes against time since the run started (from `UncertaintyPredicted` events),
each target as a dashed line, and a line of text saying where the rule stands ("not yet
identifiable", the newest U, "target reached: ..." or "not reached: ...").

Shown only for a procedure with a [stop] rule (the main window shows it on the first such
event). Log scale: U falls roughly as one over the square root of the attitudes.
"""

from __future__ import annotations

import math

import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget

from procedures.events import Event, TargetNotReached, TargetReached, UncertaintyPredicted

#: (event field, target key, legend name, colour) of each quantity
SERIES = (("u_az_deg", "az", "azimuth", "#1f77b4"), ("u_zen_deg", "zen", "zenith", "#2e9d3a"),
          ("u_tf_deg", "tf", "toolface", "#d62728"))


class UncertaintyPlot(QWidget):
    """Predicted U against time, the targets, and the rule's state in one line."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.state = QLabel("stop rule: waiting for the first attitude")
        self.state.setWordWrap(True)
        layout.addWidget(self.state)
        self.plot = pg.PlotWidget()
        self.plot.setLogMode(y=True)
        self.plot.setLabel("left", "predicted U (k=2)", units="deg")
        self.plot.setLabel("bottom", "time since the run started", units="s")
        self.plot.addLegend(offset=(-10, 10))
        self.plot.showGrid(x=True, y=True, alpha=0.3)
        layout.addWidget(self.plot, 1)
        self.points: dict[str, tuple[list[float], list[float]]] = {}
        self.curves: dict[str, pg.PlotDataItem] = {}
        for _, key, name, colour in SERIES:
            self.points[key] = ([], [])
            self.curves[key] = self.plot.plot([], [], name=name, pen=pg.mkPen(colour, width=2),
                                              symbol="o", symbolSize=5, symbolBrush=colour)
        self.target_lines: dict[str, pg.InfiniteLine] = {}

    def clear(self) -> None:
        """Forget the last run."""
        for key, (xs, ys) in self.points.items():
            xs.clear()
            ys.clear()
            self.curves[key].setData([], [])
        for line in self.target_lines.values():
            self.plot.removeItem(line)
        self.target_lines.clear()
        self.state.setText("stop rule: waiting for the first attitude")

    def set_targets(self, targets: dict[str, float]) -> None:
        """Draw each target (deg, by key "az", "zen", "tf") as a dashed line."""
        colours = {key: colour for _, key, _, colour in SERIES}
        for key, value in targets.items():
            if key in self.target_lines or key not in colours:
                continue
            # the plot's y axis is log10: a horizontal line sits at log10 of its value
            line = pg.InfiniteLine(pos=math.log10(value), angle=0, pen=pg.mkPen(
                colours[key], width=1, style=Qt.PenStyle.DashLine))
            self.plot.addItem(line)
            self.target_lines[key] = line

    def show_event(self, event: Event) -> None:
        """Take one of the stop rule's events (GUI thread)."""
        if isinstance(event, UncertaintyPredicted):
            self.set_targets(event.targets)
            if event.reason:
                self.state.setText(f"after {event.after_attitudes} attitudes: {event.reason}")
                return
            shown = []
            for field, key, name, _ in SERIES:
                value = getattr(event, field)
                if value is None or value <= 0:
                    continue
                xs, ys = self.points[key]
                xs.append(float(event.elapsed_s))
                ys.append(float(value))
                self.curves[key].setData(xs, ys)
                shown.append(f"U({name}) {value:.4f}°")
            self.state.setText(f"after {event.after_attitudes} attitudes: {', '.join(shown)}")
        elif isinstance(event, TargetReached):
            self.set_targets(event.targets)
            self.state.setText(f"target reached: {event.reason}")
        elif isinstance(event, TargetNotReached):
            self.set_targets(event.targets)
            self.state.setText(f"stop rule: {event.reason}")
