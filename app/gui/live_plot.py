"""Live plots of the probe's readings: magnetometer and accelerometer components, |T| and |g|.

Readings are pushed from any thread into a lock-protected inbox; a GUI timer moves them
into a ring buffer (10 minutes at 1000 readings/s) and redraws at most `fps` times a
second. Each redraw decimates the visible window to min/max pairs per pixel column, so a
frame costs the same whether the window holds a second or ten minutes.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pyqtgraph as pg
from numpy.typing import ArrayLike
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget

from app.gui.ring_buffer import CHANNELS, ReadingRing, peak_decimate

HISTORY_S = 600.0
MAX_RATE_HZ = 1000.0
_COLOURS = ("#d62728", "#2ca02c", "#1f77b4", "#444444")


class LivePlot(QWidget):
    """Magnetometer (nT) and accelerometer (m/s^2) against time, rolling window."""

    def __init__(
        self,
        parent: QWidget | None = None,
        history_s: float = HISTORY_S,
        rate_hz: float = MAX_RATE_HZ,
        window_s: float = 60.0,
        fps: float = 15.0,
    ) -> None:
        super().__init__(parent)
        self.ring = ReadingRing(int(history_s * rate_hz))
        self.history_s = history_s
        self._window_s = float(window_s)
        self._t0: float | None = None
        self._inbox: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._lock = threading.Lock()
        self._dirty = False
        self._x_range = (0.0, 0.0)
        self._y_top = [0.0, 0.0]
        self.decimate = True
        # optional: called each frame for [(host_time, mag3, acc3), ...] (e.g. RunBridge)
        self.feed: Callable[[], list[tuple[float, Any, Any]]] | None = (
            None  # False hands every visible reading to pyqtgraph (benchmarks)
        )

        pg.setConfigOptions(antialias=False)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.mag_plot = pg.PlotWidget(name="magnetometer")
        self.acc_plot = pg.PlotWidget(name="accelerometer")
        self.acc_plot.setXLink(self.mag_plot)
        self.curves: list[pg.PlotDataItem] = []
        for plot, names, unit in (
            (self.mag_plot, CHANNELS[0:4], "nT"),
            (self.acc_plot, CHANNELS[4:8], "m/s²"),
        ):
            plot.setBackground("w")
            plot.showGrid(x=True, y=True, alpha=0.3)
            plot.setLabel("left", "magnetometer" if unit == "nT" else "accelerometer", units=unit)
            plot.setLabel("bottom", "time", units="s")
            item = plot.getPlotItem()
            item.setClipToView(False)  # decimation is done here, per pixel column
            item.setDownsampling(auto=False)
            item.hideButtons()
            item.enableAutoRange(x=False, y=False)
            for name, colour in zip(names, _COLOURS, strict=True):
                curve = plot.plot(name=name, pen=pg.mkPen(colour, width=1))
                curve.setSkipFiniteCheck(True)
                self.curves.append(curve)
            # the legend is a plain label outside the plot: pyqtgraph's LegendItem is
            # re-measured on every paint, a large share of a frame
            legend = QLabel(
                "  ".join(
                    f'<span style="color:{c}">&#9644; {n}</span>'
                    for n, c in zip(names, _COLOURS, strict=True)
                )
            )
            legend.setTextFormat(Qt.TextFormat.RichText)
            layout.addWidget(legend)
            layout.addWidget(plot, 1)

        self._timer = QTimer(self)
        self._timer.setInterval(int(1000 / fps))
        self._timer.timeout.connect(self._tick)
        self._timer.start()

    @property
    def window_s(self) -> float:
        """Width of the rolling window in seconds (at most the history kept)."""
        return self._window_s

    @window_s.setter
    def window_s(self, seconds: float) -> None:
        if not 0 < seconds <= self.history_s:
            raise ValueError(f"window must be between 0 and {self.history_s:g} s")
        self._window_s = float(seconds)
        self._x_range = (0.0, 0.0)
        self._dirty = True

    def push(self, t: ArrayLike, mag: ArrayLike, acc: ArrayLike) -> None:
        """Queue readings from any thread: host times (s), mag (n,3) nT, acc (n,3) m/s^2."""
        item = (
            np.asarray(t, dtype=np.float64).reshape(-1),
            np.asarray(mag, dtype=np.float64).reshape(-1, 3),
            np.asarray(acc, dtype=np.float64).reshape(-1, 3),
        )
        with self._lock:
            self._inbox.append(item)

    def push_samples(self, samples: Sequence[object]) -> None:
        """Queue `drivers.types.Sample`-like objects (host_time, mag, acc)."""
        if not samples:
            return
        self.push(
            [s.host_time for s in samples],  # type: ignore[attr-defined]
            [s.mag for s in samples],  # type: ignore[attr-defined]
            [s.acc for s in samples],  # type: ignore[attr-defined]
        )

    def clear(self) -> None:
        """Drop every reading (a new run starts a new time axis)."""
        with self._lock:
            self._inbox.clear()
        self.ring.clear()
        self._t0 = None
        self._x_range = (0.0, 0.0)
        self._y_top = [0.0, 0.0]
        self._dirty = True

    def drain(self) -> int:
        """Move queued readings into the ring buffer; returns how many."""
        with self._lock:
            inbox, self._inbox = self._inbox, []
        if self.feed is not None:
            rows = self.feed()
            if rows:
                inbox.append(
                    (
                        np.fromiter((r[0] for r in rows), dtype=np.float64, count=len(rows)),
                        np.array([r[1] for r in rows], dtype=np.float64).reshape(-1, 3),
                        np.array([r[2] for r in rows], dtype=np.float64).reshape(-1, 3),
                    )
                )
        n = 0
        for t, mag, acc in inbox:
            if self._t0 is None and t.shape[0]:
                self._t0 = float(t[0])
            self.ring.extend(t, mag, acc)
            n += t.shape[0]
        if n:
            self._dirty = True
        return n

    def _tick(self) -> None:
        self.drain()
        if self._dirty and self.isVisible():
            self.redraw()

    def _pixel_width(self) -> int:
        vb = self.mag_plot.getPlotItem().getViewBox()
        return max(int(vb.width()), 100)

    def redraw(self) -> None:
        """Decimate the visible window to the plot's pixel width and hand it to the curves."""
        self._dirty = False
        t, v = self.ring.window(self._window_s)
        if t.shape[0] == 0:
            for curve in self.curves:
                curve.setData([], [])
            return
        t_rel = t - (self._t0 if self._t0 is not None else t[0])
        td: np.ndarray
        vd: np.ndarray
        if self.decimate:
            td, vd = peak_decimate(t_rel, v, self._pixel_width())
        else:
            td, vd = t_rel, v
        for i, curve in enumerate(self.curves):
            curve.setData(td, vd[i])
        self._scroll_to(float(t_rel[-1]))
        self._scale_to(float(vd[3].max()), float(vd[7].max()))

    def _scale_to(self, t_max: float, g_max: float) -> None:
        """Symmetric y ranges of about 1.15 |T| and 1.15 |g|, changed only in steps.

        Every component lies within +-|vector|, so these ranges hold every curve; they move
        only when the magnitude leaves a band around the range, so the axes (and the
        technician's eye) are not rescaled every frame.
        """
        for i, (plot, top) in enumerate(((self.mag_plot, t_max), (self.acc_plot, g_max))):
            if not math.isfinite(top) or top <= 0:
                continue
            current = self._y_top[i]
            if current and top * 1.02 <= current <= top * 1.4:
                continue
            self._y_top[i] = top * 1.15
            plot.setYRange(-self._y_top[i], self._y_top[i], padding=0)

    def _scroll_to(self, last: float) -> None:
        """Keep the newest reading in view, moving the axis in steps of a tenth of the window.

        A range that moves every frame makes both time axes regenerate their ticks and
        labels every frame; stepping keeps the axes' cached drawing most of the time.
        """
        lo, hi = self._x_range
        width = self._window_s
        if lo <= last <= hi and hi - lo == width + width / 10:
            return
        hi = max(last, width) + width / 10
        self._x_range = (hi - width - width / 10, hi)
        self.mag_plot.setXRange(*self._x_range, padding=0)

    def warm_up(self) -> None:
        """Draw one frame of typical readings offscreen, then forget them.

        The first frame at a new scale builds glyph caches and tick layouts (tens of ms);
        doing it when the window opens keeps that out of the first run.
        """
        t = np.linspace(0.0, 1.0, 200)
        mag = np.c_[50000.0 * np.cos(t), 50000.0 * np.sin(t), 0 * t]
        acc = np.c_[9.8 * np.sin(t), 9.8 * np.cos(t), 0 * t]
        self.push(t, mag, acc)
        self.drain()
        self.redraw()
        self.grab()
        self.clear()

    def stop(self) -> None:
        """Stop the redraw timer (the widget is going away)."""
        self._timer.stop()
