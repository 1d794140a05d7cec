"""The technician's main window: devices, run, live plots, results, sessions.

Nothing slow runs on the GUI thread. Connecting, homing, resetting, fitting and making
certificates go through `Background`; a run goes through the engine's own worker thread
and reaches the window only as queued signals from `RunBridge`. The Abort button is never
disabled while a run is alive, and closing during a run asks first, then aborts (the
engine stops the table) and closes once the engine's thread has ended.
"""

from __future__ import annotations

import gc
import math
import sys
import time
from pathlib import Path
from typing import Any

from PySide6.QtCore import Qt, QTimer, QUrl
from PySide6.QtGui import QAction, QCloseEvent, QDesktopServices
from PySide6.QtWidgets import (
    QComboBox,
    QFileDialog,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QMainWindow,
    QMessageBox,
    QProgressBar,
    QPushButton,
    QSplitter,
    QTableView,
    QTabWidget,
    QVBoxLayout,
    QWidget,
)

from app.gui.attitude_panel import AttitudePanel
from app.gui.attitude_table import AttitudeTableModel
from app.gui.gc_guard import GuiThreadCollector
from app.gui.lab_panel import LabPanel
from app.gui.live_plot import LivePlot
from app.gui.messages import user_message, user_message_for
from app.gui.results_panel import ResultsPanel, ResultSummary
from app.gui.run_bridge import RunBridge, names_reference
from app.gui.services import Devices, GuiServices, RunJob
from app.gui.sessions_browser import SessionsBrowser
from app.gui.status_lights import StatusLights
from app.gui.thermal_panel import ThermalPanel
from app.gui.uncertainty_plot import UncertaintyPlot
from app.gui.worker import Background
from procedures import simbench
from procedures.events import (
    Event,
    Fault,
    Moved,
    Recorded,
    ReferenceConnected,
    ReferenceLost,
    Settled,
    SettleDwell,
)

#: the procedure the list opens on: a calibration with a fit, not the quickest entry
#: (which is "verification", no fit at all)
DEFAULT_PROCEDURE = "standard-36"


def format_eta(seconds: float) -> str:
    """'ETA 3 min 05 s' style; '' when unknown."""
    if not math.isfinite(seconds) or seconds < 0:
        return ""
    s = int(round(seconds))
    return f"ETA {s // 60} min {s % 60:02d} s" if s >= 60 else f"ETA {s} s"


def tune_process() -> None:
    """Process-wide settings for a GUI that shares its interpreter with a run's threads.

    The engine, recorder, probe reader (and in practice mode the simulators) share the GIL
    with the GUI thread: handing it over every 1 ms instead of Python's default 5 ms keeps
    painting from queueing behind them. Freezing what exists after start-up (Qt, numpy,
    pyqtgraph objects) keeps full garbage collections, which stop every thread, short:
    one took 52 ms in bench/bench_event_loop.py before this.
    """
    sys.setswitchinterval(0.001)
    gc.collect()
    gc.freeze()


class MainWindow(QMainWindow):
    """magbench: connect, run, watch, review, certify."""

    def __init__(self, services: GuiServices, sim: bool = False) -> None:
        super().__init__()
        self.services = services
        self.sim = sim
        self.devices: Devices | None = None
        self.job: RunJob | None = None
        self.last_outcome: dict[str, Any] | None = None
        self.last_certificate: list[Path] = []
        self.errors_shown: list[str] = []
        self._closing = False
        self._ask_before_closing = True  # False once a signal asked the process to end
        self._preparing = False  # a session is being recorded, its engine not yet started
        self.background = Background(self)
        self.collector = GuiThreadCollector(self)
        self.collector.start()
        self.bridge = RunBridge(self)
        self.setWindowTitle("magbench — calibration bench" + (" (simulated)" if sim else ""))
        self.resize(1400, 900)
        self._build()
        self._wire()
        self._set_idle()
        self.plot.warm_up()

    # --- layout ------------------------------------------------------------------------
    def _build(self) -> None:
        central = QWidget()
        outer = QVBoxLayout(central)
        self.banner = QLabel("")
        self.banner.setWordWrap(True)
        self.banner.setStyleSheet(
            "background:#fde4e4; color:#8a0000; border:1px solid #d01b1b; padding:8px;"
            "font-weight:bold;"
        )
        self.banner.hide()
        outer.addWidget(self.banner)
        split = QSplitter(Qt.Orientation.Horizontal)
        outer.addWidget(split, 1)
        self.setCentralWidget(central)

        # devices column
        left = QWidget()
        ll = QVBoxLayout(left)
        box = QGroupBox("Devices")
        bl = QVBoxLayout(box)
        self.mode = QComboBox()
        self.mode.addItem("Simulated bench (practice)", "sim")
        self.mode.addItem("Bench hardware (bench file)", "bench")
        self.mode.setCurrentIndex(0 if self.sim or self.services.bench_path is None else 1)
        self.bench_label = QLabel(self.services.bench_label())
        self.bench_label.setWordWrap(True)
        bl.addWidget(self.mode)
        bl.addWidget(self.bench_label)
        row = QHBoxLayout()
        self.connect_button = QPushButton("Connect")
        self.disconnect_button = QPushButton("Disconnect")
        row.addWidget(self.connect_button)
        row.addWidget(self.disconnect_button)
        bl.addLayout(row)
        row = QHBoxLayout()
        self.home_button = QPushButton("Home")
        self.reset_button = QPushButton("Reset fault")
        row.addWidget(self.home_button)
        row.addWidget(self.reset_button)
        bl.addLayout(row)
        ll.addWidget(box)
        self.lights = StatusLights()
        ll.addWidget(self.lights, 1)
        split.addWidget(left)

        self.tabs = QTabWidget()
        split.addWidget(self.tabs)
        split.setStretchFactor(1, 1)
        split.setSizes([300, 1100])

        # run tab
        run = QWidget()
        rl = QVBoxLayout(run)
        top = QHBoxLayout()
        form_box = QGroupBox("Procedure")
        form = QFormLayout(form_box)
        self.procedure = QComboBox()
        for name, label in self.services.procedures():
            self.procedure.addItem(label, name)
        self.procedure.setCurrentIndex(max(0, self.procedure.findData(DEFAULT_PROCEDURE)))
        self.unit = QLineEdit()
        self.unit.setPlaceholderText("serial number on the probe's label")
        self.operator = QLineEdit()
        self.operator.setPlaceholderText("your name")
        form.addRow("procedure", self.procedure)
        form.addRow("unit serial", self.unit)
        form.addRow("operator", self.operator)
        buttons = QHBoxLayout()
        self.start_button = QPushButton("Start")
        self.pause_button = QPushButton("Pause")
        self.resume_button = QPushButton("Resume")
        self.abort_button = QPushButton("Abort")
        self.abort_button.setStyleSheet(
            "QPushButton:enabled{background:#d01b1b;color:white;font-weight:bold}"
        )
        for b in (self.start_button, self.pause_button, self.resume_button, self.abort_button):
            buttons.addWidget(b)
        form.addRow(buttons)
        self.progress = QProgressBar()
        self.progress.setFormat("step %v of %m")
        self.eta = QLabel("")
        self.run_state = QLabel("idle")
        form.addRow("progress", self.progress)
        form.addRow("", self.eta)
        form.addRow("state", self.run_state)
        top.addWidget(form_box, 1)
        self.attitude_panel = AttitudePanel()
        top.addWidget(self.attitude_panel, 1)
        rl.addLayout(top)
        lower = QSplitter(Qt.Orientation.Horizontal)
        self.plot = LivePlot()
        self.plot.feed = self.bridge.take_readings
        self.plot.reference_feed = self.bridge.take_reference_readings
        # the chamber's status and temperatures under the live plot, shown with a chamber
        self.thermal = ThermalPanel()
        self.thermal.plot.feed = self.bridge.take_temperatures
        self.thermal.hide()
        plots = QSplitter(Qt.Orientation.Vertical)
        plots.addWidget(self.plot)
        plots.addWidget(self.thermal)
        # the stop rule's predicted U, shown from its first event (a procedure with [stop])
        self.uncertainty = UncertaintyPlot()
        self.uncertainty.hide()
        plots.addWidget(self.uncertainty)
        lower.addWidget(plots)
        self.table_model = AttitudeTableModel(self)
        self.table_view = QTableView()
        self.table_view.setModel(self.table_model)
        self.table_view.verticalHeader().setVisible(False)
        # fixed widths, set once per plan: ResizeToContents would measure every row on
        # every update, tens of ms per attitude on the GUI thread
        self.table_view.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.Interactive)
        lower.addWidget(self.table_view)
        lower.setSizes([560, 660])
        rl.addWidget(lower, 1)
        self.tabs.addTab(run, "Run")

        self.results = ResultsPanel()
        self.tabs.addTab(self.results, "Results")
        self.sessions = SessionsBrowser()
        self.tabs.addTab(self.sessions, "Sessions")
        self.lab = LabPanel(lambda: self.services.store)
        self.tabs.addTab(self.lab, "Lab")

        menu = self.menuBar().addMenu("&File")
        self.open_db_action = QAction("Open database…", self)
        menu.addAction(self.open_db_action)
        quit_action = QAction("Quit", self)
        quit_action.triggered.connect(self.close)
        menu.addAction(quit_action)
        dev = self.menuBar().addMenu("&Devices")
        self.sim_action = QAction("Start simulators and connect", self)
        dev.addAction(self.sim_action)
        self.statusBar().showMessage(self._store_line())

    def _wire(self) -> None:
        self.connect_button.clicked.connect(self.connect_devices)
        self.disconnect_button.clicked.connect(self.disconnect_devices)
        self.sim_action.triggered.connect(self._connect_sim)
        self.home_button.clicked.connect(self.home)
        self.reset_button.clicked.connect(self.reset_fault)
        self.start_button.clicked.connect(self.start_run)
        self.pause_button.clicked.connect(self.pause_run)
        self.resume_button.clicked.connect(self.resume_run)
        self.abort_button.clicked.connect(self.abort_run)
        self.results.certificate_requested.connect(self.make_certificate)
        self.sessions.reanalyse_requested.connect(self.reanalyse)
        self.sessions.show_requested.connect(self.show_session)
        self.sessions.resume_requested.connect(self.resume_session)
        self.open_db_action.triggered.connect(self._open_db)
        self.unit.textChanged.connect(self._update_buttons)
        self.operator.textChanged.connect(self._update_buttons)
        b = self.bridge
        b.started.connect(self._on_started)
        b.progress.connect(self._on_progress)
        b.commanded.connect(self.attitude_panel.set_commanded)
        b.actual.connect(self.attitude_panel.set_actual)
        b.attitude.connect(self._on_attitude)
        b.turntable.connect(self._on_turntable)
        b.fault.connect(self._on_fault)
        b.paused.connect(lambda: self._set_run_state("paused: press Resume to continue"))
        b.resumed.connect(lambda: self._set_run_state("running"))
        b.message.connect(lambda text: self.statusBar().showMessage(text, 10000))
        b.finished.connect(self._on_finished)
        b.chamber.connect(self.thermal.show_polled)
        b.soak.connect(self.thermal.plot.show_soak)
        b.ramp.connect(self.thermal.plot.show_ramp)
        b.reference.connect(self._on_reference)
        b.disturbed.connect(self.plot.add_disturbed)
        b.uncertainty.connect(self._on_uncertainty)
        self._poll = QTimer(self)
        self._poll.setInterval(250)
        self._poll.timeout.connect(self._poll_devices)
        self._poll.start()
        self.sessions.set_backend(self.services)

    # --- state -------------------------------------------------------------------------
    def running(self) -> bool:
        """True while a run's engine thread is alive."""
        return self.job is not None and self.job.alive()

    def _set_idle(self) -> None:
        self.lights.show_disconnected()
        self._update_buttons()

    def _update_buttons(self) -> None:
        connected = self.devices is not None
        running = self.running() or self._preparing
        busy = self.background.busy()
        self.connect_button.setEnabled(not connected and not busy)
        self.sim_action.setEnabled(not connected and not busy)
        self.mode.setEnabled(not connected)
        self.disconnect_button.setEnabled(connected and not running)
        self.home_button.setEnabled(connected and not running)
        self.reset_button.setEnabled(connected and not running)
        ready = bool(self.unit.text().strip()) and bool(self.operator.text().strip())
        self.start_button.setEnabled(connected and not running and ready and not busy)
        paused = running and self.job is not None and self.job.pause_requested
        self.pause_button.setEnabled(running and not paused)
        self.resume_button.setEnabled(running and paused)
        self.abort_button.setEnabled(running)  # always reachable during a run
        self.procedure.setEnabled(not running)
        self.unit.setEnabled(not running)
        self.operator.setEnabled(not running)

    def _set_run_state(self, text: str) -> None:
        self.run_state.setText(text)
        self._update_buttons()

    # --- errors ------------------------------------------------------------------------
    def show_error(self, exc: BaseException | str) -> None:
        """Explain an error in plain words with the action to take (banner + status bar)."""
        text = exc if isinstance(exc, str) else user_message(exc)
        self.errors_shown.append(text)
        self.banner.setText(text)
        self.banner.show()
        self.statusBar().showMessage(text.split("\n")[0], 30000)
        self._update_buttons()

    def clear_error(self) -> None:
        """Hide the error banner."""
        self.banner.hide()
        self.banner.setText("")

    # --- devices -------------------------------------------------------------------------
    def _connect_sim(self) -> None:
        self.mode.setCurrentIndex(0)
        self.connect_devices()

    def connect_devices(self) -> None:
        """Connect to the bench hardware, or start the simulators and connect to them."""
        sim = self.mode.currentData() == "sim"
        procedure = str(self.procedure.currentData())
        self.clear_error()
        self.statusBar().showMessage("connecting…")
        self.background.run(
            lambda: self.services.connect(
                sim=sim,
                unit=self.unit.text().strip() or None,
                thermal=self.services.is_thermal(procedure),
            ),
            self._connected,
            self._device_error,
            name="magbench-connect",
        )
        self._update_buttons()

    def _connected(self, devices: Devices) -> None:
        if self._closing:
            devices.close()
            return
        self.devices = devices
        self.lights.show_identity(devices.identity)
        self._show_chamber(devices)
        self._show_reference()
        self.statusBar().showMessage(f"connected: {devices.description}", 10000)
        self._update_buttons()

    def _show_chamber(self, devices: Devices) -> None:
        """The thermal panel while a chamber is connected (practice mode may have just
        started or stopped its simulator for the procedure)."""
        self.thermal.setVisible(devices.chamber is not None)
        if devices.chamber is None:
            self.thermal.box.show_disconnected()

    def _show_reference(self) -> None:
        """The reference's pane and light on a bench with a reference magnetometer only."""
        shown = self.services.has_reference()
        self.plot.show_reference(shown)
        self.lights.reference_box.setVisible(shown)

    def _on_reference(self, event: object) -> None:
        match event:
            case ReferenceConnected():
                # the run has one, whatever the bench file said when the window opened
                self.plot.show_reference(True)
                self.lights.show_reference_connected(event)
            case ReferenceLost():
                self.lights.show_reference_lost(event.error, stops_run=False)
                self.statusBar().showMessage(
                    f"reference magnetometer lost, the run goes on without it: {event.error}",
                    30000,
                )

    def _device_error(self, exc: BaseException) -> None:
        self.show_error(exc)

    def disconnect_devices(self) -> None:
        """Close the drivers (and the simulators, if started here)."""
        if self.devices is None or self.running():
            return
        devices, self.devices = self.devices, None
        devices.close()
        self.lights.show_disconnected()
        self.thermal.box.show_disconnected()
        self.statusBar().showMessage("disconnected", 5000)
        self._update_buttons()

    def home(self) -> None:
        """Home the turntable (off the GUI thread)."""
        if self.devices is None:
            return
        devices = self.devices
        self.statusBar().showMessage("homing…")
        self.background.run(
            devices.home,
            lambda _: self.statusBar().showMessage("homed", 5000),
            self.show_error,
            name="magbench-home",
        )
        self._update_buttons()

    def reset_fault(self) -> None:
        """Clear a latched turntable fault (after the emergency stop is released)."""
        if self.devices is None:
            return
        devices = self.devices

        def done(_: object) -> None:
            self.clear_error()
            self.statusBar().showMessage("fault cleared", 5000)

        self.background.run(devices.reset, done, self.show_error, name="magbench-reset")

    def _poll_devices(self) -> None:
        devices = self.devices
        if devices is None:
            return
        status = devices.last_status()
        if status is not None:
            self._on_turntable(status)
        rate = self.bridge.rate_hz if self.running() else 0.0
        self.lights.show_probe(devices.probe_stats(), rate)
        if self.running():
            self.lights.show_reference_field(self.bridge.latest_reference)
        chamber = devices.chamber_view()
        if chamber is not None:
            self.thermal.box.show_view(chamber)
        self._update_buttons()

    def _on_turntable(self, status: Any) -> None:
        self.lights.show_turntable(status)
        att = getattr(status, "attitude", None)
        if att is not None:
            self.attitude_panel.set_actual(att.alpha_deg, att.theta_deg, att.phi_deg)

    # --- run -------------------------------------------------------------------------------
    def start_run(self) -> None:
        """Start the chosen procedure on the connected bench.

        Loading the procedure, optimising its order and recording the session happen off
        the GUI thread (the order optimisation of a 72-attitude plan takes a while).
        """
        if self.devices is None or self.running() or self.background.busy():
            return
        self._clear_run_views()
        devices = self.devices
        procedure = str(self.procedure.currentData())
        unit, operator = self.unit.text().strip(), self.operator.text().strip()
        self.tabs.setCurrentIndex(0)
        self._preparing = True
        self._set_run_state("preparing the session…")

        def prepare() -> RunJob:
            # practice mode: the chamber's simulator too for a thermal procedure
            self.services.ready_devices(devices, self.services.is_thermal(procedure))
            self._practice_unit(devices, unit)
            return self.services.start_run(
                devices, procedure=procedure, unit=unit, operator=operator, bridge=self.bridge
            )

        self.background.run(
            prepare,
            self._job_started,
            self._start_failed,
            name="magbench-prepare-run",
        )
        self._update_buttons()

    def _practice_unit(self, devices: Devices, unit: str | None) -> None:
        """In practice mode, make the simulated probe the unit `unit` (off the GUI thread).

        The simulators start when the window connects, usually before a serial is typed;
        a trainee's probe must then report the serial they enter, not a default one.
        """
        if devices.sim is None or not unit or simbench.serial_of(devices.sim) == unit:
            return
        simbench.set_unit(devices.sim, unit, self.services.bench(), devices.sim_options)
        devices.identity = devices.probe.identify()

    def _job_started(self, job: RunJob) -> None:
        self._preparing = False
        if self.devices is not None:
            self.lights.show_identity(self.devices.identity)
            self._show_chamber(self.devices)
        self._show_reference()
        self.job = job
        self._set_run_state("running")
        if self._closing:  # the window was closed while the session was being prepared
            job.abort()

    def _start_failed(self, exc: BaseException) -> None:
        self._preparing = False
        if self.devices is not None:
            self._show_chamber(self.devices)
        self._set_run_state("idle")
        self.show_error(exc)  # a bad serial, a bad procedure: explained, nothing runs
        if self._closing:
            self.close()

    def _clear_run_views(self) -> None:
        """Forget the last run's error, plots, reference light and results (a run starts)."""
        self.clear_error()
        self.plot.clear()
        self.bridge.clear_reference()
        self.lights.show_reference_idle()
        self.thermal.plot.clear()
        self.uncertainty.clear()
        self.uncertainty.hide()
        self.results.clear()

    def resume_session(self, session_id: int) -> None:
        """Continue a stored session at its first attitude not fully recorded."""
        if self.devices is None:
            self.show_error("Not connected to the bench: press Connect, then Resume run again.")
            return
        if self.running():
            return
        self._clear_run_views()
        devices = self.devices
        self.tabs.setCurrentIndex(0)
        self._preparing = True
        self._set_run_state("preparing the session…")
        unit = next((r.unit_serial for r in self.sessions.rows if r.id == session_id), None)

        def prepare() -> RunJob:
            self.services.ready_devices(devices, bool(self.services.store.plateaus(session_id)))
            self._practice_unit(devices, unit)
            return self.services.resume_run(devices, session_id, bridge=self.bridge)

        self.background.run(
            prepare,
            self._job_started,
            self._start_failed,
            name="magbench-prepare-resume",
        )
        self._update_buttons()

    def pause_run(self) -> None:
        """Pause before the next move."""
        if self.job is not None:
            self.job.pause()
            self._set_run_state("pausing: the table stops before the next move")

    def resume_run(self) -> None:
        """Continue a paused run."""
        if self.job is not None:
            self.job.resume()
            self._set_run_state("running")

    def abort_run(self) -> None:
        """Abort: the table is stopped, everything recorded is kept, the session resumable."""
        if self.job is not None and self.job.alive():
            self.job.abort()
            self._set_run_state("aborting: stopping the turntable…")

    def _on_started(self, session_id: object, plan: object) -> None:
        self.table_model.set_plan(list(plan))  # type: ignore[call-overload]
        self.table_view.resizeColumnsToContents()
        digits = self.table_view.fontMetrics().horizontalAdvance("360.000") + 12
        for col in (5, 6, 7):  # actual angles arrive later: room for them now
            self.table_view.setColumnWidth(col, digits)
        self.table_view.setColumnWidth(
            9, self.table_view.fontMetrics().horizontalAdvance("stable in 10.0 s") + 12
        )
        done = self.services.done_indices(int(session_id))  # type: ignore[call-overload]
        for idx in done:
            self.table_model.update(idx, state="done")
        n = len(self.table_model.rows)
        # QProgressBar.setValue repaints synchronously: not in the same turn as the reset
        QTimer.singleShot(0, lambda: self._on_progress(len(done), n, float("nan")))
        self._current_idx: int | None = None
        self.statusBar().showMessage(f"session {session_id} started", 10000)

    def _on_progress(self, done: int, total: int, eta_s: float) -> None:
        self.progress.setMaximum(max(total, 1))
        self.progress.setValue(done)
        self.eta.setText(format_eta(eta_s))

    def _on_attitude(self, idx: int, state: str, event: object) -> None:
        if idx < 0:
            idx = getattr(self, "_current_idx", None) or 0
        else:
            self._current_idx = idx
        changes: dict[str, Any] = {"state": state}
        match event:
            case Moved() | Recorded():
                changes["actual"] = tuple(float(x) for x in event.actual)
        match event:
            case SettleDwell():
                changes["settle"] = event.state
            case Settled():
                spread = event.mag_spread_nt
                changes["settle"] = event.state + (
                    f" (spread {spread:.0f} nT)" if math.isfinite(spread) else ""
                )
            case Recorded():
                st = event.settle
                stable = st.get("stable")
                secs = st.get("settle_s")
                changes["settle"] = ("stable" if stable else "NOT stable (timeout)") + (
                    f" in {secs:.1f} s" if isinstance(secs, float) else ""
                )
                changes["n_readings"] = int(event.readings)
        self.table_model.update(idx, **changes)
        row = self.table_model.row_of(idx)
        if row is not None and state == "moving":  # once per attitude
            self.table_view.scrollTo(self.table_model.index(row, 0))

    def _on_uncertainty(self, event: Event) -> None:
        """The stop rule's events: its plot shows from the first one."""
        self.uncertainty.show()
        self.uncertainty.show_event(event)

    def _on_fault(self, fault: Fault) -> None:
        if names_reference(fault):
            self.lights.show_reference_lost(fault.error, stops_run=True)
        self.show_error(user_message_for(fault.type, fault.error))

    def _on_finished(self, outcome: object) -> None:
        o: dict[str, Any] = dict(outcome)  # type: ignore[call-overload]
        status = o.get("status")
        for idx in self.table_model.in_progress():  # its readings are kept, not used
            self.table_model.update(
                idx,
                state="failed" if status == "failed" else "interrupted",
                settle="re-acquired on resume",
            )
        self.statusBar().showMessage(f"run {status}", 10000)
        if status == "completed":
            self._set_run_state(f"complete: session {o.get('session_id')} recorded and fitted")
        elif status == "acquired":  # every attitude recorded, the fit refused the data
            self._set_run_state(
                f"recorded, not fitted: session {o.get('session_id')} kept; reanalyse it "
                "with other free parameters from the Sessions tab"
            )
            self.show_error(str(o.get("error")))
        elif status == "aborted":
            self._set_run_state(
                f"aborted: table stopped, data kept; session {o.get('session_id')} can be "
                "resumed from the Sessions tab"
            )
        elif status == "failed":
            self._set_run_state(
                f"stopped on a fault: session {o.get('session_id')} kept and resumable"
            )
        if o.get("error_exc") is not None and status != "failed":
            self.show_error(o["error_exc"])
        # The rest in three turns of the event loop, so that filling the results, painting
        # them and re-reading the sessions list never add up to one long stall.
        QTimer.singleShot(0, lambda: self._finish_results(o))

    def _finish_results(self, o: dict[str, Any]) -> None:
        summary = o.get("summary")
        if isinstance(summary, ResultSummary) and not self._closing:
            self.results.show_result(summary)  # filled while its tab is hidden
            QTimer.singleShot(0, lambda: self.tabs.setCurrentWidget(self.results))
        QTimer.singleShot(0, lambda: self._finish_sessions(o))

    def _finish_sessions(self, o: dict[str, Any]) -> None:
        if not self._closing:
            self.sessions.refresh()
            if o.get("session_id") is not None:
                self.sessions.select_session(int(o["session_id"]))
        self.last_outcome = o
        if self._closing:
            self.close()

    # --- results, sessions, certificates -------------------------------------------------
    def show_session(self, session_id: int, revision: object = None) -> None:
        """Show a stored fit revision in the Results tab."""
        try:
            summary = self.services.summary(session_id, None if revision is None else int(revision))  # type: ignore[call-overload]
        except Exception as exc:
            self.show_error(exc)
            return
        self.results.show_result(summary)
        self.tabs.setCurrentWidget(self.results)

    def reanalyse(self, session_id: int, free: tuple[str, ...], robust: bool) -> None:
        """Refit a stored session with other options, as a new revision (off the GUI thread)."""
        self.statusBar().showMessage(f"reanalysing session {session_id}…")

        def done(revision: int) -> None:
            self.statusBar().showMessage(
                f"session {session_id}: new revision {revision} stored", 10000
            )
            self.sessions.refresh()
            self.sessions.select_session(session_id)
            self.show_session(session_id, revision)

        self.background.run(
            lambda: self.services.reanalyse(session_id, free, robust),
            done,
            self.show_error,
            name="magbench-reanalyse",
        )

    def make_certificate(self) -> None:
        """Generate the certificate of the shown result and open it."""
        s = self.results.summary
        if s is None:
            return
        out_dir = self.services.certificate_dir()
        self.statusBar().showMessage("generating the certificate…")

        def done(paths: list[Path]) -> None:
            self.last_certificate = list(paths)
            pdfs = [p for p in paths if p.suffix == ".pdf"]
            self.statusBar().showMessage(f"certificate written: {', '.join(map(str, paths))}")
            if pdfs and self.services.open_files:
                QDesktopServices.openUrl(QUrl.fromLocalFile(str(pdfs[0])))

        self.background.run(
            lambda: self.services.certificate(s.session, s.revision, out_dir),
            done,
            self.show_error,
            name="magbench-certificate",
        )

    def _store_line(self) -> str:
        """The status bar's line naming the store and the register certificates use."""
        return f"database: {self.services.db_label()}; {self.services.register_label()}"

    def _open_db(self) -> None:
        # a file dialog opens files: on a PostgreSQL store it starts in the default folder
        from procedures.store import default_db_path

        path, _ = QFileDialog.getOpenFileName(
            self,
            "Open session database",
            str((self.services.db_path or default_db_path()).parent),
            "SQLite (*.sqlite *.db);;All files (*)",
        )
        if not path:
            return
        try:
            self.services.open_db(Path(path))
        except Exception as exc:
            self.show_error(exc)
            return
        self.statusBar().showMessage(self._store_line())
        self.sessions.refresh()

    # --- closing -----------------------------------------------------------------------
    def confirm(self, title: str, text: str) -> bool:
        """Ask a yes/no question (tests replace this)."""
        answer = QMessageBox.question(
            self,
            title,
            text,
            QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
            QMessageBox.StandardButton.No,
        )
        return answer == QMessageBox.StandardButton.Yes

    def close_without_asking(self) -> None:
        """Close as if "Yes" was answered: a run is aborted (table stopped, data kept).

        For SIGTERM and Ctrl+C in the terminal that started the GUI: nobody may be at the
        screen to answer a question.
        """
        self._ask_before_closing = False
        self.close()

    def closeEvent(self, event: QCloseEvent) -> None:  # noqa: N802
        if self.running() or self._preparing:
            if not self._closing:
                if self._ask_before_closing and not self.confirm(
                    "A run is in progress",
                    "A calibration run is in progress. Abort it, stop the turntable and "
                    "close? Everything recorded so far is kept and the session can be "
                    "resumed later.",
                ):
                    event.ignore()
                    return
                self._closing = True
                self.abort_run()
                self.setEnabled(False)
                self.statusBar().showMessage("stopping the turntable safely, then closing…")
            event.ignore()  # closes from _on_finished once the engine has stopped
            return
        self._closing = True
        self.shutdown()
        event.accept()

    def shutdown(self, timeout: float = 30.0) -> None:
        """Stop timers, wait for background calls, end the run, close devices."""
        self._poll.stop()
        self.plot.stop()
        self.thermal.plot.stop()
        if self.job is not None:
            self.job.abort()
            self.job.join(timeout)
        deadline = time.monotonic() + timeout
        self.background.join_all(max(0.0, deadline - time.monotonic()))
        self.services.stop_runs(max(0.0, deadline - time.monotonic()))
        if self.devices is not None:
            devices, self.devices = self.devices, None
            devices.close()
        self.services.close()
        self.collector.stop()
