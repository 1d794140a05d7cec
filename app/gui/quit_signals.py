"""SIGTERM and Ctrl+C close the window as a technician would, run aborted safely.

Python runs a signal handler only between bytecodes, and Qt's event loop runs none while
it waits for events: the signal would wait for the next mouse move. `signal.set_wakeup_fd`
makes the C-level handler write a byte to a socket that a QSocketNotifier watches, so the
loop wakes, runs a slot in Python, and the handler runs with it.
"""

from __future__ import annotations

import contextlib
import signal
import socket
from collections.abc import Callable, Iterator
from types import FrameType

from PySide6.QtCore import QObject, QSocketNotifier, QTimer

SIGNALS = (signal.SIGTERM, signal.SIGINT)


@contextlib.contextmanager
def closing_on_signals(parent: QObject, close: Callable[[], None]) -> Iterator[None]:
    """While inside, SIGTERM and SIGINT call `close()` from the event loop (main thread)."""
    receive, send = socket.socketpair()
    send.setblocking(False)
    receive.setblocking(False)
    notifier = QSocketNotifier(receive.fileno(), QSocketNotifier.Type.Read, parent)

    def drain() -> None:
        with contextlib.suppress(OSError):
            receive.recv(512)

    notifier.activated.connect(drain)

    def handler(_signum: int, _frame: FrameType | None) -> None:
        QTimer.singleShot(0, close)  # not inside the handler: close() may wait on Qt

    previous_fd = signal.set_wakeup_fd(send.fileno(), warn_on_full_buffer=False)
    previous = {s: signal.signal(s, handler) for s in SIGNALS}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        signal.set_wakeup_fd(previous_fd)
        notifier.setEnabled(False)
        notifier.deleteLater()
        receive.close()
        send.close()
