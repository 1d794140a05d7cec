"""Vertical bands over the full height of a plot: the disturbed spells of the field.

One item per plot paints every band in one pass (a pyqtgraph LinearRegionItem per band is
two draggable lines and a hover handler each: 40 spells on three panes cost a frame).
A band narrower than a pixel is drawn a pixel wide, so a short spell in a ten-minute
window stays visible.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import pyqtgraph as pg
from PySide6.QtCore import QRectF, Qt
from PySide6.QtGui import QPainter


class SpanShade(pg.GraphicsObject):
    """Bands (start, end) in the plot's x units, filled with `brush`, under the curves."""

    def __init__(self, brush: Any) -> None:
        super().__init__()
        self._brush = pg.mkBrush(brush)
        self.spans: list[tuple[float, float]] = []
        self.setZValue(-10)

    def set_spans(self, spans: Sequence[tuple[float, float]]) -> None:
        """Replace the bands (sorted by start)."""
        self.prepareGeometryChange()
        self.spans = [(float(a), float(b)) for a, b in spans]
        self.update()

    def viewRangeChanged(self) -> None:  # noqa: N802 - pyqtgraph's hook
        self.prepareGeometryChange()  # the bands span the view's height
        self.update()

    def _y_range(self) -> tuple[float, float] | None:
        vb = self.getViewBox()
        if vb is None:
            return None
        y0, y1 = vb.viewRange()[1]
        return float(y0), float(y1)

    def boundingRect(self) -> QRectF:  # noqa: N802 - Qt's name
        y = self._y_range()
        if y is None or not self.spans:
            return QRectF()
        px = self.pixelWidth() or 0.0
        a, b = self.spans[0][0], max(end for _, end in self.spans) + px
        return QRectF(a, y[0], b - a, y[1] - y[0])

    def paint(self, painter: QPainter, *args: Any) -> None:
        y = self._y_range()
        if y is None:
            return
        px = self.pixelWidth() or 0.0
        painter.setPen(Qt.PenStyle.NoPen)
        painter.setBrush(self._brush)
        for a, b in self.spans:
            painter.drawRect(QRectF(a, y[0], max(b - a, px), y[1] - y[0]))
