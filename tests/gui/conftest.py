"""GUI tests run offscreen, every test must leave no thread of its own behind, no test may
open a modal dialog nobody answers (offscreen it would block forever), and every test's Qt
garbage is collected on the GUI thread before the next test runs."""

from __future__ import annotations

import gc
import os
import threading
import time
from collections.abc import Iterator

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import pytest  # noqa: E402
from PySide6.QtWidgets import QFileDialog, QMessageBox  # noqa: E402


@pytest.fixture(autouse=True)
def no_unanswered_dialogs(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Fail, instead of hanging, a test that reaches a message box or file dialog."""
    opened: list[str] = []

    def refuse(kind: str, answer: object):  # type: ignore[no-untyped-def]
        def dialog(*args: object, **kw: object) -> object:
            opened.append(f"{kind}: {[a for a in args if isinstance(a, str)]}")
            return answer

        return dialog

    no = QMessageBox.StandardButton.No
    for name in ("question", "warning", "critical", "information"):
        monkeypatch.setattr(QMessageBox, name, refuse(f"QMessageBox.{name}", no))
    monkeypatch.setattr(QFileDialog, "getOpenFileName", refuse("QFileDialog", ("", "")))
    monkeypatch.setattr(QFileDialog, "getSaveFileName", refuse("QFileDialog", ("", "")))
    yield
    assert not opened, f"unanswered modal dialogs opened: {opened}"


@pytest.fixture(autouse=True)
def no_stray_threads() -> Iterator[None]:
    """Fail a test that leaves a thread running (the engine, a simulator, a reader)."""
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + 5.0
    while True:
        stray = [t for t in threading.enumerate() if t not in before and t.is_alive()]
        if not stray or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert not stray, f"threads left running: {[t.name for t in stray]}"


@pytest.fixture(autouse=True)
def qt_garbage_collected_here() -> Iterator[None]:
    """Collect the test's garbage cycles on this (the GUI) thread once it is over. Left
    behind, a cycle holding Qt widgets is collected by whichever thread next triggers the
    collector: a later test's recorder thread then destroyed widgets while this thread
    destroyed others, and each waited on the other (a Qt mutex against the GIL; the
    deadlock app/gui/gc_guard.py prevents in the application). Seen in a fresh-clone run:
    tests/test_recorder_backlog.py hung after the GUI tests on the same worker."""
    yield
    gc.collect()
