"""Engine events (worker thread) to Qt signals (GUI thread).

The run engine calls `RunBridge.listener(event)` from its worker thread. The bridge lives
in the GUI thread, so every signal emitted from the worker is delivered through the GUI
thread's event queue (a queued connection): slots never run on the worker, the worker
never waits for the GUI. Live readings skip the signal queue altogether: they go into
a lock-protected list that the live plot takes at its frame rate, so 1000 readings/s cost
the event loop nothing per reading. The probe's temperature is kept the same way, one
value per THERMAL_STEP_S (it moves over minutes), for the thermal plot. The reference
magnetometer's readings (a few a second) are kept the same way for the live plot, the
newest one for the status light; its connection, loss and disturbed spells are signals.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from PySide6.QtCore import QObject, Signal

from procedures.events import (
    Acquiring,
    AttitudeStarted,
    ChamberPolled,
    Event,
    Fault,
    FieldDisturbed,
    Moved,
    Paused,
    Progress,
    RampDone,
    RampStage,
    RampStarted,
    Reading,
    Recorded,
    ReferenceConnected,
    ReferenceLost,
    ReferenceReading,
    Resumed,
    Settled,
    SettleDwell,
    SettleTimeout,
    Soaking,
    SoakOutcome,
    SoakStarted,
    TargetNotReached,
    TargetReached,
    UncertaintyPredicted,
)

#: the thermal plot keeps one probe temperature per this many wall seconds
THERMAL_STEP_S = 0.5


def names_reference(fault: Fault) -> bool:
    """Whether a run's fault is the reference magnetometer's: its driver's errors
    (`drivers.refmag.RefmagError` and subclasses, messages starting 'refmag:') or the
    run's own reference checks (types named Reference...)."""
    return fault.type.startswith(("Refmag", "Reference")) or fault.error.startswith("refmag:")


class RunBridge(QObject):
    """Re-emits engine events as signals; see module docstring for the threading."""

    started = Signal(object, object)  # session id, plan (list of plan entries)
    progress = Signal(int, int, float)  # attitudes done, attitudes planned, ETA s (nan unknown)
    attitude = Signal(int, str, object)  # plan index, state, the procedures.events event
    commanded = Signal(float, float, float)  # alpha, theta, phi deg
    actual = Signal(float, float, float)
    turntable = Signal(object)  # drivers.types.TurntableStatus
    probe = Signal(object, float)  # ProbeStats, measured rate (readings/s)
    fault = Signal(object)  # procedures.events.Fault
    paused = Signal()
    resumed = Signal()
    message = Signal(str)
    chamber = Signal(object)  # procedures.events.ChamberPolled (the engine's chamber poll)
    soak = Signal(object)  # procedures.events.SoakStarted, Soaking, Soaked or SoakTimeout
    ramp = Signal(object)  # procedures.events.RampStarted, RampStage or RampDone
    reference = Signal(object)  # procedures.events.ReferenceConnected or ReferenceLost
    disturbed = Signal(object)  # procedures.events.FieldDisturbed
    finished = Signal(object)  # dict: state, session_id, error, ...
    uncertainty = Signal(object)  # UncertaintyPredicted, TargetReached or TargetNotReached

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._lock = threading.Lock()
        self._pending: list[tuple[float, Any, Any]] = []
        self.readings_seen = 0
        self._rate_t0 = time.monotonic()
        self._rate_n = 0
        self.rate_hz = 0.0
        self._temps: list[tuple[float, float]] = []
        self._temp_t = -math.inf
        self._references: list[ReferenceReading] = []
        #: the newest reference reading (the status light shows its rate), None before one
        self.latest_reference: ReferenceReading | None = None

    def take_readings(self) -> list[tuple[float, Any, Any]]:
        """(host_time, mag, acc) of every reading since the last call (GUI thread)."""
        with self._lock:
            out, self._pending = self._pending, []
        return out

    def take_temperatures(self) -> list[tuple[float, float]]:
        """(host_time, probe deg C) kept since the last call (GUI thread)."""
        with self._lock:
            out, self._temps = self._temps, []
        return out

    def take_reference_readings(self) -> list[ReferenceReading]:
        """Every `ReferenceReading` since the last call, in order (GUI thread)."""
        with self._lock:
            out, self._references = self._references, []
        return out

    def clear_reference(self) -> None:
        """Forget the reference's readings (a new run)."""
        with self._lock:
            self._references = []
            self.latest_reference = None

    # --- called from the engine's threads ----------------------------------------------
    def _reading(self, e: Reading) -> None:
        with self._lock:
            self._pending.append((e.host_time, e.mag, e.acc))
            if e.host_time - self._temp_t >= THERMAL_STEP_S:
                self._temp_t = e.host_time
                self._temps.append((e.host_time, e.temp_c))
            self.readings_seen += 1
            self._rate_n += 1
            now = time.monotonic()
            if now - self._rate_t0 >= 1.0:
                self.rate_hz = self._rate_n / (now - self._rate_t0)
                self._rate_t0, self._rate_n = now, 0

    def listener(self, event: Event) -> None:
        """`procedures.engine` listener: map a typed event to a signal."""
        match event:
            case Reading():
                self._reading(event)
            case Progress():
                eta = event.eta_s
                self.progress.emit(
                    int(event.done), int(event.total), float("nan") if eta is None else float(eta)
                )
            case AttitudeStarted():
                cmd = event.commanded
                self.commanded.emit(float(cmd[0]), float(cmd[1]), float(cmd[2]))
                self.attitude.emit(int(event.idx), "moving", event)
            case Moved():
                act = event.actual
                self.actual.emit(float(act[0]), float(act[1]), float(act[2]))
                self.attitude.emit(int(event.idx), "settling", event)
            case SettleDwell() | Settled():
                self.attitude.emit(-1, "settling", event)  # -1: the attitude in progress
            case Acquiring():
                self.attitude.emit(-1, "recording", event)
            case Recorded():
                self.attitude.emit(int(event.idx), "done", event)
            case Paused():
                self.paused.emit()
            case Resumed():
                self.resumed.emit()
            case Fault():
                self.fault.emit(event)
            case ChamberPolled():
                self.chamber.emit(event)
            case SoakStarted() | Soaking() | SoakOutcome():
                self.soak.emit(event)
            case RampStarted() | RampStage() | RampDone():
                self.ramp.emit(event)
            case ReferenceReading():
                with self._lock:
                    self._references.append(event)
                    self.latest_reference = event
            case ReferenceConnected() | ReferenceLost():
                self.reference.emit(event)
            case FieldDisturbed():
                self.disturbed.emit(event)
            case UncertaintyPredicted() | TargetReached() | TargetNotReached():
                self.uncertainty.emit(event)
            case SettleTimeout():
                self.message.emit("an attitude did not settle within the settle timeout")
