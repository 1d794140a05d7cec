"""GUI tests run offscreen, and every test must leave no thread of its own behind."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import pytest  # noqa: E402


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
