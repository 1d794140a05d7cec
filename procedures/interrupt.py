"""Ctrl-C (SIGINT) and SIGTERM while a run records: stop the table, keep every reading.

While an engine runs, both signals only *ask* for a stop (a flag the driving loop reads):
no KeyboardInterrupt is raised, so no `Thread.join` is interrupted (on Python 3.11 a join
interrupted once returns at once afterwards, with the engine still running) and a second
signal cannot skip the stop. Outside the engine, SIGTERM is turned into KeyboardInterrupt
so homing or connecting ends as Ctrl-C does (the driver sends stop on its way out).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _in_main_thread() -> bool:
    # Python delivers signals to the main thread only, and only it may set handlers.
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def _handlers(handler: Callable[[int, FrameType | None], Any],
              sigs: tuple[signal.Signals, ...]) -> Iterator[None]:
    if not _in_main_thread():  # a GUI worker: the GUI stops its own runs
        yield
        return
    previous = {s: signal.signal(s, handler) for s in sigs}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


@contextlib.contextmanager
def stop_requests(on_signal: Callable[[str], None]) -> Iterator[None]:
    """While inside, SIGINT and SIGTERM call `on_signal(name)` (in the main thread, between
    two bytecodes: it must only set flags) instead of interrupting the program."""
    def handler(signum: int, _frame: FrameType | None) -> None:
        on_signal(signal.Signals(signum).name)

    with _handlers(handler, STOP_SIGNALS):
        yield


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While inside, SIGTERM raises KeyboardInterrupt as Ctrl-C does (not: die at once)."""
    def handler(_signum: int, _frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    with _handlers(handler, (signal.SIGTERM,)):
        yield


def ignore_further_stops() -> None:
    """After a signal has stopped a run: the process only finishes recording the stop and
    prints how to resume, so SIGINT and SIGTERM change nothing from here to its exit (a
    second Ctrl-C 50 ms after the first arrived after the run's handlers were gone and
    killed the process after its resume line: exit -2 instead of 2)."""
    if _in_main_thread():
        for s in STOP_SIGNALS:
            signal.signal(s, signal.SIG_IGN)
