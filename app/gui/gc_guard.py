"""Cyclic garbage collected on the GUI thread only, while a window lives.

Python's collector runs in whichever thread crosses an allocation threshold. When a worker
thread (a certificate, a fit, a connection) collects a cycle that holds Qt objects, their
C++ destructors run off the GUI thread while the GUI thread may be destroying widgets too,
and the two wait on each other for ever (a Qt mutex against the GIL): a full test run hung
so, the certificate thread collecting while it imported pandas. The usual remedy for
PySide/PyQt programs with threads: no automatic collection while the GUI lives, and a
GUI-thread timer that collects the generations the automatic collector would have.
"""

from __future__ import annotations

import gc

from PySide6.QtCore import QObject, QTimer

#: how often the GUI thread looks at the collector's counts (a collection of generation 0
#: takes well under a millisecond)
CHECK_INTERVAL_MS = 250

_active = 0  # windows with a collector running; automatic collection is back at 0
_was_enabled = True


def _release() -> None:
    global _active
    _active = max(0, _active - 1)
    if _active == 0 and _was_enabled:
        gc.enable()


class GuiThreadCollector(QObject):
    """Turns automatic collection off for as long as it runs, and collects from a timer."""

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._timer = QTimer(self)
        self._timer.timeout.connect(self.collect_due)
        self._running = False

    def start(self) -> None:
        """Collect on this (the GUI) thread from now on."""
        global _active, _was_enabled
        if self._running:
            return
        if _active == 0:
            _was_enabled = gc.isenabled()
            gc.disable()
        _active += 1
        self._running = True
        # a window deleted without stop() still gives automatic collection back
        self.destroyed.connect(_release_if_running(self))
        self._timer.start(CHECK_INTERVAL_MS)

    def collect_due(self) -> int:
        """Collect the oldest generation whose count passed its threshold; its number, or
        -1 when none is due."""
        counts, limits = gc.get_count(), gc.get_threshold()
        due = -1
        for generation in range(3):
            if counts[generation] > limits[generation]:
                due = generation
        if due >= 0:
            gc.collect(due)
        return due

    def stop(self) -> None:
        """Give collection back to Python (call once the worker threads are joined)."""
        if not self._running:
            return
        self._timer.stop()
        self._running = False
        gc.collect()
        _release()


def _release_if_running(collector: GuiThreadCollector) -> object:
    def on_destroyed(*_: object) -> None:
        if collector._running:  # noqa: SLF001 - deleted without stop()
            collector._running = False  # noqa: SLF001
            _release()

    return on_destroyed
