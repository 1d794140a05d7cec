"""Engine events (worker thread) to Qt signals (GUI thread).

The run engine calls `RunBridge.listener(event)` from its worker thread. The bridge lives
in the GUI thread, so every signal emitted from the worker is delivered through the GUI
thread's event queue (a queued connection): slots never run on the worker, the worker
never waits for the GUI. Live readings skip the signal queue altogether: they go into
a lock-protected list that the live plot takes at its frame rate, so 1000 readings/s cost
the event loop nothing per reading.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from PySide6.QtCore import QObject, Signal


class RunBridge(QObject):
    """Re-emits engine events as signals; see module docstring for the threading."""

    started = Signal(object, object)  # session id, plan (list of plan entries)
    progress = Signal(int, int, float)  # attitudes done, attitudes planned, ETA s (nan unknown)
    attitude = Signal(int, str, object)  # plan index, state, info dict
    commanded = Signal(float, float, float)  # alpha, theta, phi deg
    actual = Signal(float, float, float)
    turntable = Signal(object)  # drivers.types.TurntableStatus
    probe = Signal(object, float)  # ProbeStats, measured rate (readings/s)
    fault = Signal(object)  # the exception
    paused = Signal()
    resumed = Signal()
    message = Signal(str)
    finished = Signal(object)  # dict: state, session_id, error, ...

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._lock = threading.Lock()
        self._pending: list[tuple[float, Any, Any]] = []
        self.readings_seen = 0
        self._rate_t0 = time.monotonic()
        self._rate_n = 0
        self.rate_hz = 0.0

    def take_readings(self) -> list[tuple[float, Any, Any]]:
        """(host_time, mag, acc) of every reading since the last call (GUI thread)."""
        with self._lock:
            out, self._pending = self._pending, []
        return out

    # --- called from the engine's threads ----------------------------------------------
    def _reading(self, d: dict[str, Any]) -> None:
        with self._lock:
            self._pending.append((d["host_time"], d["mag"], d["acc"]))
            self.readings_seen += 1
            self._rate_n += 1
            now = time.monotonic()
            if now - self._rate_t0 >= 1.0:
                self.rate_hz = self._rate_n / (now - self._rate_t0)
                self._rate_t0, self._rate_n = now, 0

    def listener(self, event: Any) -> None:
        """`procedures.engine` listener: map an Event(kind, data) to a signal."""
        kind, d = event.kind, event.data
        if kind == "reading":
            self._reading(d)
        elif kind == "progress":
            eta = d.get("eta_s")
            self.progress.emit(
                int(d["done"]), int(d["total"]), float("nan") if eta is None else float(eta)
            )
        elif kind == "attitude":
            cmd = d["commanded"]
            self.commanded.emit(float(cmd[0]), float(cmd[1]), float(cmd[2]))
            self.attitude.emit(int(d["idx"]), "moving", dict(d))
        elif kind == "moved":
            act = d["actual"]
            self.actual.emit(float(act[0]), float(act[1]), float(act[2]))
            self.attitude.emit(int(d["idx"]), "settling", {"actual": act})
        elif kind == "settle":
            self.attitude.emit(-1, "settling", dict(d))  # -1: the attitude in progress
        elif kind == "acquire":
            self.attitude.emit(-1, "recording", dict(d))
        elif kind == "recorded":
            self.attitude.emit(int(d["idx"]), "done", dict(d))
        elif kind == "pause":
            self.paused.emit()
        elif kind == "resume":
            self.resumed.emit()
        elif kind == "fault":
            self.fault.emit(dict(d))
        elif kind == "settle_timeout":
            self.message.emit("an attitude did not settle within the settle timeout")
