"""Run a slow call (a fit, a certificate, a connection) off the GUI thread, result via a signal.

A plain Python thread per call; its outcome comes back to the GUI thread through a queued
Qt signal. `join_all()` waits for every call still running, so a window can close cleanly.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from PySide6.QtCore import QObject, Signal


class _Relay(QObject):
    done = Signal(object, object)  # (callback, value)


class Background(QObject):
    """Starts calls in threads and delivers `on_done(value)` or `on_error(exc)` in the GUI."""

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._relay = _Relay()
        # emitted from worker threads, received in this object's (GUI) thread: queued
        self._relay.done.connect(self._deliver)
        self._threads: list[threading.Thread] = []

    def run(
        self,
        fn: Callable[[], Any],
        on_done: Callable[[Any], None],
        on_error: Callable[[BaseException], None],
        name: str = "magbench-gui-call",
    ) -> threading.Thread:
        """Call fn() in a new thread."""

        def body() -> None:
            try:
                value = fn()
            except BaseException as exc:  # noqa: BLE001 - handed to the GUI to explain
                self._relay.done.emit(on_error, exc)
            else:
                self._relay.done.emit(on_done, value)

        thread = threading.Thread(target=body, name=name, daemon=True)
        self._threads = [t for t in self._threads if t.is_alive()]
        self._threads.append(thread)
        thread.start()
        return thread

    def busy(self) -> bool:
        """True while any call is still running."""
        return any(t.is_alive() for t in self._threads)

    def join_all(self, timeout: float = 10.0) -> None:
        """Wait for every call still running."""
        for t in self._threads:
            t.join(timeout)
        self._threads = [t for t in self._threads if t.is_alive()]

    @staticmethod
    def _deliver(callback: Callable[[Any], None], value: Any) -> None:
        callback(value)
