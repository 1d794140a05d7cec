"""The run tab's thermal chamber: its status lights and a plot of the probe's and the
chamber air's temperatures over time, with the plateau's setpoint, band and soak state, or
a ramp's stage and target.

The chamber lights are fed from two sources that read the same controller: the GUI's
status poller (`services.Devices.chamber_view`, also between runs) and the engine's own
chamber polls during a run (`procedures.events.ChamberPolled`). The probe's temperature
comes from its readings (`RunBridge.take_temperatures`, one per half second), so the
plot shows it during soaks and attitudes alike. Time is wall time since the run started:
in a simulated run the soaks are sped up, so a bench hour of soak takes less.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import QFormLayout, QGroupBox, QHBoxLayout, QLabel, QVBoxLayout, QWidget

from app.gui.status_lights import Light
from procedures.events import (
    ChamberPolled,
    RampDone,
    RampStage,
    RampStarted,
    Soaked,
    Soaking,
    SoakOutcome,
    SoakStarted,
)

PROBE_COLOUR = "#d62728"
AIR_COLOUR = "#1f77b4"
SETPOINT_COLOUR = "#2e9d3a"
#: redraws of the temperature plot per second (temperatures move over minutes)
REDRAW_HZ = 2.0


def _c(value: float | None) -> str:
    return "—" if value is None else f"{value:.1f} °C"


class ChamberBox(QGroupBox):
    """Connected, at setpoint, ramping, alarm bits; mode, setpoints, air, heater output."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__("Chamber", parent)
        form = QFormLayout(self)
        form.setLabelAlignment(Qt.AlignmentFlag.AlignLeft)
        self.connected = Light("connected")
        self.at_setpoint = Light("at setpoint")
        self.ramping = Light("ramping")
        self.alarm = Light("alarm")
        self.sensor_break = Light("sensor break")
        self.over_temperature = Light("over-temperature trip")
        self.lights = (
            self.connected,
            self.at_setpoint,
            self.ramping,
            self.alarm,
            self.sensor_break,
            self.over_temperature,
        )
        for light in self.lights:
            form.addRow(light)
        self.mode = QLabel("—")
        self.setpoint = QLabel("—")
        self.working_setpoint = QLabel("—")
        self.air = QLabel("—")
        self.heater = QLabel("—")
        self.error = QLabel("")
        self.error.setWordWrap(True)
        self.error.setStyleSheet("color:#d01b1b")
        form.addRow("mode", self.mode)
        form.addRow("setpoint", self.setpoint)
        form.addRow("working setpoint", self.working_setpoint)
        form.addRow("air", self.air)
        form.addRow("heater output", self.heater)
        form.addRow(self.error)
        self.show_disconnected()

    def show_disconnected(self) -> None:
        """Nothing known: no chamber connected."""
        for light in self.lights:
            light.set_state("unknown")
        self.connected.set_state("off")
        for label in (self.mode, self.setpoint, self.working_setpoint, self.air, self.heater):
            label.setText("—")
        self.error.setText("")

    def show_status(self, st: Any) -> None:
        """A `drivers.types.ChamberStatus` or a `ChamberPolled` (the same fields)."""
        self.connected.set_state("on")
        self.at_setpoint.set_state("on" if st.at_setpoint else "off")
        self.ramping.set_state("busy" if st.ramping else "off")
        self.alarm.set_state("bad" if st.alarm else "off")
        self.sensor_break.set_state("bad" if st.sensor_break else "off")
        self.over_temperature.set_state("bad" if st.over_temperature else "off")
        self.working_setpoint.setText(_c(st.working_setpoint_c))
        self.air.setText("sensor broken" if st.air_c is None else _c(st.air_c))
        self.heater.setText(f"{st.heater_pct:.0f} %" + (" (cooling)" if st.heater_pct < 0 else ""))

    def show_settings(self, settings: Any) -> None:
        """A `drivers.types.ChamberSettings`: mode and the setpoint it was told."""
        self.mode.setText(str(settings.mode))
        self.setpoint.setText(_c(settings.setpoint_c))

    def show_view(self, view: Any) -> None:
        """A `services.ChamberView`: last status, settings and poll error."""
        if view.status is not None:
            self.show_status(view.status)
        if view.settings is not None:
            self.show_settings(view.settings)
        if view.error:
            self.connected.set_state("bad")  # the controller stopped answering
        self.error.setText(view.error)


class ThermalPlot(QWidget):
    """Probe and chamber air temperature against time, the setpoint and its soak band."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        legend = QLabel(
            f'<span style="color:{PROBE_COLOUR}">&#9644; probe</span>  '
            f'<span style="color:{AIR_COLOUR}">&#9644; chamber air</span>  '
            f'<span style="color:{SETPOINT_COLOUR}">- - setpoint and soak band</span>'
        )
        legend.setTextFormat(Qt.TextFormat.RichText)
        self.soak_label = QLabel("no soak yet")
        self.soak_label.setWordWrap(True)
        layout.addWidget(legend)
        layout.addWidget(self.soak_label)
        self.plot = pg.PlotWidget(name="temperatures")
        self.plot.setBackground("w")
        self.plot.showGrid(x=True, y=True, alpha=0.3)
        self.plot.setLabel("left", "temperature", units="°C")
        self.plot.setLabel("bottom", "time since the run started (min)")
        self.plot.getAxis("bottom").enableAutoSIPrefix(False)  # no "(x0.001)" minutes
        self.plot.getPlotItem().hideButtons()
        self.probe_curve = self.plot.plot(name="probe", pen=pg.mkPen(PROBE_COLOUR, width=2))
        self.air_curve = self.plot.plot(name="chamber air", pen=pg.mkPen(AIR_COLOUR, width=1))
        self.band = pg.LinearRegionItem(
            orientation="horizontal",
            movable=False,
            brush=pg.mkBrush(46, 157, 58, 40),
            pen=pg.mkPen(None),
        )
        self.setpoint_line = pg.InfiniteLine(
            angle=0, movable=False, pen=pg.mkPen(SETPOINT_COLOUR, style=Qt.PenStyle.DashLine)
        )
        self.plot.addItem(self.band)
        self.plot.addItem(self.setpoint_line)
        layout.addWidget(self.plot, 1)
        #: optional: called each redraw for [(host_time, probe deg C), ...] (RunBridge)
        self.feed: Callable[[], list[tuple[float, float]]] | None = None
        self.soak_state = ""  # "", "soaking", "soaked", "timeout", "ramp <stage>", "ramp done"
        self._ramp: RampStarted | None = None  # the ramp touring now (its spec)
        self.plateau_key = ""  # the plateau soaking or last soaked
        self.setpoint_c: float | None = None
        self.band_c: float | None = None
        self._t0: float | None = None
        self.probe_t: list[float] = []  # wall times, s
        self.probe_c: list[float] = []
        self.air_t: list[float] = []
        self.air_c: list[float] = []
        self._dirty = False
        self._timer = QTimer(self)
        self._timer.setInterval(int(1000 / REDRAW_HZ))
        self._timer.timeout.connect(self._tick)
        self._timer.start()
        self.clear()

    def clear(self) -> None:
        """Forget every point and the soak: a new run starts a new time axis."""
        if self.feed is not None:
            self.feed()  # drop what the last run left behind
        self._t0 = None
        for series in (self.probe_t, self.probe_c, self.air_t, self.air_c):
            series.clear()
        self.soak_state, self.setpoint_c, self.band_c = "", None, None
        self.plateau_key = ""
        self._ramp = None
        self.soak_label.setText("no soak yet")
        self.band.hide()
        self.setpoint_line.hide()
        self._dirty = True
        self.redraw()

    def add_probe(self, points: list[tuple[float, float]]) -> None:
        """Probe temperatures: (wall time s, deg C) each."""
        for t, c in points:
            self._start(t)
            self.probe_t.append(float(t))
            self.probe_c.append(float(c))
        self._dirty = self._dirty or bool(points)

    def add_air(self, t: float, air_c: float | None) -> None:
        """One chamber air temperature (None: a broken sensor, left as a gap)."""
        self._start(t)
        self.air_t.append(float(t))
        self.air_c.append(float("nan") if air_c is None else float(air_c))
        self._dirty = True

    def show_polled(self, event: ChamberPolled) -> None:
        """An engine chamber poll: its air temperature joins the plot."""
        self.add_air(event.time, event.air_c)

    def show_soak(self, event: Any) -> None:
        """A soak event: the setpoint and band, and the soak state in words."""
        match event:
            case SoakStarted():
                self.soak_state, self.plateau_key = "soaking", event.key
                self.setpoint_c, self.band_c = event.setpoint_c, event.band_c
                self.band.setRegion((event.setpoint_c - event.band_c,
                                     event.setpoint_c + event.band_c))
                self.setpoint_line.setValue(event.setpoint_c)
                self.band.show()
                self.setpoint_line.show()
                self.soak_label.setText(
                    f"soaking at plateau {event.key}: setpoint {event.setpoint_c:.1f} °C, "
                    f"band ±{event.band_c:g} °C, slope under "
                    f"{event.max_slope_c_per_min:g} °C/min over {event.window_s:g} s"
                )
            case Soaking():
                slope = (
                    "" if event.slope_c_per_min is None
                    else f", slope {event.slope_c_per_min:+.2f} °C/min"
                )
                where = (
                    "" if self.setpoint_c is None
                    else f" (setpoint {self.setpoint_c:.1f} ± {self.band_c:g} °C)"
                )
                self.soak_label.setText(
                    f"soaking at plateau {self.plateau_key}: probe {event.probe_c:.1f} °C"
                    f"{where}{slope}, "
                    f"{event.elapsed_s / 60:.1f} min of bench time"
                )
            case SoakOutcome():
                self.soak_state = "soaked" if isinstance(event, Soaked) else "timeout"
                verdict = (
                    "soaked" if isinstance(event, Soaked)
                    else "NOT soaked (timeout, recorded; the run goes on)"
                )
                self.soak_label.setText(
                    f"plateau {event.key} {verdict}: probe {_c(event.last_c)} after "
                    f"{event.soak_s / 60:.1f} min of bench time (setpoint "
                    f"{event.setpoint_c:.1f} °C)"
                )

    def show_ramp(self, event: Any) -> None:
        """A ramp event: the stage in words, the setpoint line at the stage's target (no
        soak band: the probe is meant to trail the air while the attitudes are toured)."""
        match event:
            case RampStarted():
                self._ramp = event
                self.band.hide()
                if event.stage == "down" and event.down_to_c is not None:
                    self._target(event.down_to_c)
                else:
                    self._target(event.to_c)
                down = ("" if event.down_to_c is None
                        else f", then down to {event.down_to_c:g} °C")
                again = "resumed, " if event.resumed else ""
                self.soak_state = f"ramp {event.stage}"
                self.soak_label.setText(
                    f"ramp ({again}{event.stage}): {event.from_c:g} → {event.to_c:g} °C at "
                    f"{event.rate_c_per_min:g} °C/min, hold {event.hold_min:g} min{down}; "
                    f"touring the ramp's attitudes, {event.readings} readings a visit"
                )
            case RampStage():
                r = self._ramp
                self.soak_state = f"ramp {event.stage}"
                so_far = (f"{event.visits} visits, {event.bench_s / 60:.0f} min of bench "
                          "time so far")
                if event.stage == "hold" and r is not None:
                    self._target(r.to_c)
                    text = f"ramp (hold): at {r.to_c:g} °C for {r.hold_min:g} min"
                elif event.stage == "down" and r is not None and r.down_to_c is not None:
                    self._target(r.down_to_c)
                    text = f"ramp (down): to {r.down_to_c:g} °C"
                else:
                    text = f"ramp ({event.stage})"
                self.soak_label.setText(f"{text}; {so_far}")
            case RampDone():
                self._ramp = None
                self.soak_state = "ramp done"
                self.setpoint_line.hide()
                span = ("" if event.min_c is None or event.max_c is None
                        else f", probe {event.min_c:.1f} to {event.max_c:.1f} °C")
                self.soak_label.setText(
                    f"ramp done: {event.visits} visits over "
                    f"{event.bench_s / 60:.1f} min of bench time{span}"
                )

    def _target(self, celsius: float) -> None:
        self.setpoint_c, self.band_c = celsius, None
        self.setpoint_line.setValue(celsius)
        self.setpoint_line.show()

    def _start(self, t: float) -> None:
        if self._t0 is None:
            self._t0 = float(t)

    def _tick(self) -> None:
        if self.feed is not None:
            self.add_probe(self.feed())
        if self._dirty and self.isVisible():
            self.redraw()

    def redraw(self) -> None:
        """Hand the points to the curves (minutes since the first point), at most about
        two per pixel column: a temperature moves over minutes, and an 8-hour run holds
        57,600 points per curve (400 ms a paint undecimated, on the GUI thread)."""
        self._dirty = False
        t0 = self._t0 or 0.0
        width = max(int(self.plot.getPlotItem().getViewBox().width()), 100)
        for curve, t, c in (
            (self.probe_curve, self.probe_t, self.probe_c),
            (self.air_curve, self.air_t, self.air_c),
        ):
            step = max(1, len(t) // (2 * width))
            x = (np.asarray(t[::step], dtype=float) - t0) / 60.0
            y = np.asarray(c[::step], dtype=float)
            if step > 1 and len(t) and (len(t) - 1) % step:  # the newest point always shown
                x = np.append(x, (t[-1] - t0) / 60.0)
                y = np.append(y, c[-1])
            curve.setData(x, y, connect="finite")

    def stop(self) -> None:
        """Stop the redraw timer (the widget is going away)."""
        self._timer.stop()


class ThermalPanel(QWidget):
    """The chamber's status box beside the temperature plot."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        row = QHBoxLayout(self)
        row.setContentsMargins(0, 0, 0, 0)
        self.box = ChamberBox()
        self.plot = ThermalPlot()
        row.addWidget(self.box)
        row.addWidget(self.plot, 1)

    def show_polled(self, event: ChamberPolled) -> None:
        """An engine chamber poll: the lights and the air curve."""
        self.box.show_status(event)
        self.plot.show_polled(event)
