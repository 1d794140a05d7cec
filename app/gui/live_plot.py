"""Live plots of the probe's readings: magnetometer and accelerometer components, |T| and |g|;
on a bench with a reference magnetometer, the field variation it sees (N, E, D, |Δ|, nT) on
a third pane, and the spells of disturbed field shaded on every pane.

Readings are pushed from any thread into a lock-protected inbox; a GUI timer moves them
into a ring buffer (10 minutes at 1000 readings/s) and redraws at most `fps` times a
second. Each redraw decimates the visible window to min/max pairs per pixel column, so a
frame costs the same whether the window holds a second or ten minutes. The reference
comes a few times a second (no decimation needed); its disturbed spells are shaded by one
item per pane, given new spans only when the spells or the time axis change.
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

from app.gui.reference_trace import VARIATION_CHANNELS, DisturbedSpans, VariationRing
from app.gui.ring_buffer import CHANNELS, ReadingRing, peak_decimate
from app.gui.span_shade import SpanShade

HISTORY_S = 600.0
MAX_RATE_HZ = 1000.0
#: the most reference readings a second the variation ring is sized for (the engine
#: publishes a few)
MAX_REFERENCE_HZ = 20.0
#: the reference pane's smallest half-range: a quiet field's few nT do not fill the pane
MIN_VARIATION_TOP_NT = 5.0
_COLOURS = ("#d62728", "#2ca02c", "#1f77b4", "#444444")
_SHADE = (229, 165, 10, 70)  # disturbed field: translucent amber over the curves' grid
_SHADE_SWATCH = "#f5d98f"  # the same amber on white, for the legend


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
        self.variation = VariationRing(int(history_s * MAX_REFERENCE_HZ))
        self.disturbed = DisturbedSpans()
        self._ref_inbox: list[Any] = []
        self._ref_top = 0.0
        self._shaded: tuple[object, ...] = ()  # what the shades were last drawn for
        # optional: called each frame for the ReferenceReading events since the last call
        self.reference_feed: Callable[[], Sequence[Any]] | None = None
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

        # the reference's pane, shown on a bench with a reference magnetometer
        self.ref_plot = pg.PlotWidget(name="reference")
        self.ref_plot.setXLink(self.mag_plot)
        self.ref_plot.setBackground("w")
        self.ref_plot.showGrid(x=True, y=True, alpha=0.3)
        self.ref_plot.setLabel("left", "field variation", units="nT")
        self.ref_plot.setLabel("bottom", "time", units="s")
        item = self.ref_plot.getPlotItem()
        item.setClipToView(False)
        item.setDownsampling(auto=False)
        item.hideButtons()
        item.enableAutoRange(x=False, y=False)
        self.ref_curves: list[pg.PlotDataItem] = []
        for name, colour in zip(VARIATION_CHANNELS, _COLOURS, strict=True):
            curve = self.ref_plot.plot(name=name, pen=pg.mkPen(colour, width=1))
            curve.setSkipFiniteCheck(True)
            self.ref_curves.append(curve)
        self.ref_legend = QLabel(
            "reference: "
            + "  ".join(
                f'<span style="color:{c}">&#9644; {n}</span>'
                for n, c in zip(VARIATION_CHANNELS, _COLOURS, strict=True)
            )
            + f'&nbsp;&nbsp;&nbsp;<span style="background-color:{_SHADE_SWATCH}">'
            "&nbsp;&nbsp;&nbsp;&nbsp;</span> disturbed field (shaded on every plot)"
        )
        self.ref_legend.setTextFormat(Qt.TextFormat.RichText)
        layout.addWidget(self.ref_legend)
        layout.addWidget(self.ref_plot, 1)
        self._reference_shown = False
        self.ref_legend.hide()
        self.ref_plot.hide()
        # the disturbed spells, shaded on each pane
        self.shades: dict[str, SpanShade] = {}
        for name, plot in (
            ("magnetometer", self.mag_plot),
            ("accelerometer", self.acc_plot),
            ("reference", self.ref_plot),
        ):
            self.shades[name] = SpanShade(_SHADE)
            plot.addItem(self.shades[name], ignoreBounds=True)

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

    @property
    def reference_shown(self) -> bool:
        """Whether the reference's pane is part of the plot (a bench with a reference)."""
        return self._reference_shown

    def show_reference(self, shown: bool) -> None:
        """Show or hide the reference's pane and the disturbed shading (its readings are
        kept either way)."""
        self._reference_shown = bool(shown)
        self.ref_legend.setVisible(self._reference_shown)
        self.ref_plot.setVisible(self._reference_shown)
        if not self._reference_shown:
            self._hide_shades()
        self._dirty = True

    def _hide_shades(self) -> None:
        for shade in self.shades.values():
            shade.set_spans([])
        self._shaded = ()

    def push_reference(self, readings: Sequence[Any]) -> None:
        """Queue `procedures.events.ReferenceReading`s (host_time, variation_nt NED nT,
        disturbed) from any thread."""
        if readings:
            with self._lock:
                self._ref_inbox.extend(readings)

    def add_disturbed(self, event: Any) -> None:
        """A spell of disturbed field as the engine reported it
        (`procedures.events.FieldDisturbed`: start_host_time, end_host_time or None)."""
        end = event.end_host_time
        self.disturbed.report(float(event.start_host_time), None if end is None else float(end))
        self._dirty = True

    def clear(self) -> None:
        """Drop every reading (a new run starts a new time axis)."""
        with self._lock:
            self._inbox.clear()
            self._ref_inbox.clear()
        self.ring.clear()
        self.variation.clear()
        self.disturbed.clear()
        self._ref_top = 0.0
        self._hide_shades()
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
        n += self._drain_reference()
        if n:
            self._dirty = True
        return n

    def _drain_reference(self) -> int:
        with self._lock:
            refs, self._ref_inbox = self._ref_inbox, []
        if self.reference_feed is not None:
            refs.extend(self.reference_feed())
        if not refs:
            return 0
        t = np.fromiter((r.host_time for r in refs), dtype=np.float64, count=len(refs))
        ned = np.array([r.variation_nt for r in refs], dtype=np.float64).reshape(-1, 3)
        if self._t0 is None:
            self._t0 = float(t[0])
        self.variation.extend(t, ned)
        for r in refs:
            self.disturbed.live(float(r.host_time), bool(r.disturbed))
        return len(refs)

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
        ref_last = self.variation.latest_time() if self._reference_shown else None
        if t.shape[0] == 0:
            for curve in self.curves:
                curve.setData([], [])
            if ref_last is not None and self._t0 is not None:
                self._scroll_to(ref_last - self._t0)
                self._redraw_reference()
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
        last = float(t_rel[-1])
        if ref_last is not None and self._t0 is not None:
            last = max(last, ref_last - self._t0)
        self._scroll_to(last)
        self._scale_to(float(vd[3].max()), float(vd[7].max()))
        if self._reference_shown:
            self._redraw_reference()

    def _redraw_reference(self) -> None:
        """The variation in the visible window, and the disturbed spells over every pane."""
        t0 = self._t0 if self._t0 is not None else 0.0
        lo, hi = self._x_range
        t, v = self.variation.window(lo + t0)
        x = t - t0
        for i, curve in enumerate(self.ref_curves):
            curve.setData(x, v[i])
        if t.shape[0]:
            # every component lies within +-|Δ|: a symmetric range on |Δ| holds them all
            top = max(float(v[3].max()), MIN_VARIATION_TOP_NT)
            if not (self._ref_top and top * 1.02 <= self._ref_top <= top * 1.4):
                self._ref_top = top * 1.15
                self.ref_plot.setYRange(-self._ref_top, self._ref_top, padding=0)
        key = (self.disturbed.version, lo, hi, t0)
        if key == self._shaded:
            return
        self._shaded = key
        spans = [
            (a - t0, b - t0) for a, b in self.disturbed.spans() if b - t0 >= lo and a - t0 <= hi
        ]
        for shade in self.shades.values():
            shade.set_spans(spans)

    def shaded_spans(self) -> dict[str, list[tuple[float, float]]]:
        """The spans shaded on each pane (s on the plot's time axis), by pane name."""
        return {name: list(shade.spans) for name, shade in self.shades.items()}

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
