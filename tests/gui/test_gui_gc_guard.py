"""Cycles holding Qt objects are collected on the GUI thread, never on a worker's."""

from __future__ import annotations

import gc
import threading
from typing import Any

from PySide6.QtCore import QObject

from app.gui.gc_guard import GuiThreadCollector


class _Cycle:
    """A reference cycle holding a Qt object; says on which thread it was freed."""

    freed_on: list[str] = []

    def __init__(self) -> None:
        self.me = self
        self.qt = QObject()

    def __del__(self) -> None:
        _Cycle.freed_on.append(threading.current_thread().name)


def test_while_a_window_lives_workers_never_collect_and_the_gui_thread_does(qtbot: Any) -> None:
    was = gc.isenabled()
    collector = GuiThreadCollector()
    collector.start()
    try:
        assert not gc.isenabled()
        _Cycle.freed_on.clear()

        def worker() -> None:
            for _ in range(200):
                _Cycle()  # dropped at once: garbage only the cyclic collector frees
            # More cyclic garbage, past generation 0's threshold. A freed object lowers the
            # count again, so freed allocations (the object()s this test made before) never
            # made a collection due: the test waited on the GUI thread's own allocations.
            for _ in range(2 * gc.get_threshold()[0]):
                loop: list[object] = []
                loop.append(loop)

        t = threading.Thread(target=worker, name="worker")
        t.start()
        t.join()
        assert _Cycle.freed_on == []  # nothing collected on the worker's thread
        qtbot.waitUntil(lambda: len(_Cycle.freed_on) == 200, timeout=10_000)
        assert set(_Cycle.freed_on) == {threading.main_thread().name}
    finally:
        collector.stop()
    assert gc.isenabled() == was


def test_a_collector_deleted_without_stop_gives_collection_back(qtbot: Any) -> None:
    was = gc.isenabled()
    parent = QObject()
    GuiThreadCollector(parent).start()
    assert not gc.isenabled()
    parent.deleteLater()
    qtbot.waitUntil(lambda: gc.isenabled() == was, timeout=5000)
