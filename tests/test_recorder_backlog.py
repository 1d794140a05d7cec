"""The engine's recorder stores every sample the probe queued before a stop, however long
the store takes for a backlog: a slow disk or a busy lab server must not lose the last
readings of a session (the old close() gave up after 5 s and left the rest in the queue)."""

from __future__ import annotations

import queue
import threading
import time
from pathlib import Path
from typing import Any

from drivers.types import Sample
from procedures.engine import _Recorder
from procedures.store import ReadingRow
from procedures.store.select import open_store

BACKLOG = 4 * _Recorder.MAX_BATCH  # four commits
COMMIT_S = 1.5  # each: 6 s in all, past the old 5 s


class _SlowStore:
    """A real SQLite store whose commits of readings take COMMIT_S each (a slow disk)."""

    def __init__(self, store: Any) -> None:
        self._store = store
        self.commits: list[int] = []

    def add_readings(self, attempt_id: int, rows: list[tuple[str, ReadingRow]]) -> list[int]:
        time.sleep(COMMIT_S)
        self.commits.append(len(rows))
        return list(self._store.add_readings(attempt_id, rows))


class _QueuedProbe:
    """What the recorder reads of a probe: its queue of samples, already full."""

    def __init__(self, n: int) -> None:
        self.samples: queue.Queue[Sample] = queue.Queue()
        t0 = time.time()
        for i in range(n):
            self.samples.put(Sample(t0 + i * 1e-3, i, i, (20000.0, 0.0, 45000.0),
                                    (0.0, 0.0, 9.81), 25.0))


def test_close_waits_for_a_backlog_the_store_takes_longer_than_5_s_to_commit(
        tmp_path: Path) -> None:
    store = open_store(str(tmp_path / "s.sqlite"))
    sid = store.create_session(
        operator="op", unit_serial="SN-1", probe_model="MB-3", probe_serial="SN-1",
        probe_firmware="1", bench_id="B1", bench={}, procedure_name="p",
        procedure_text="p", plan=[("a0", "fit", 0.0, 90.0, 0.0)])
    att = store.start_attempt(sid, 0)
    probe = _QueuedProbe(BACKLOG)
    slow = _SlowStore(store)
    rec = _Recorder(slow, probe, lambda _event: None)  # type: ignore[arg-type]
    rec.phase(att, "acquire", at=0.0)
    rec.start()
    t0 = time.monotonic()
    rec.close()
    waited = time.monotonic() - t0

    assert rec.error is None
    assert not rec.is_alive()
    assert probe.samples.empty()
    assert sum(slow.commits) == BACKLOG
    assert max(slow.commits) <= _Recorder.MAX_BATCH  # stored in steps, each one progress
    raw = store.raw_data(sid)
    assert [r.reading.seq for r in raw.readings] == list(range(BACKLOG))
    assert waited >= COMMIT_S * len(slow.commits) * 0.9
    store.close()


class _HungStore:
    """A store whose commit never returns until the test lets it (a dead lab server)."""

    def __init__(self) -> None:
        self.release = threading.Event()

    def add_readings(self, attempt_id: int, rows: list[tuple[str, ReadingRow]]) -> list[int]:
        self.release.wait(30)
        return list(range(len(rows)))


def test_close_gives_up_on_a_store_that_commits_nothing_and_says_how_many_are_left(
        caplog: Any) -> None:
    probe = _QueuedProbe(3 * _Recorder.MAX_BATCH)
    hung = _HungStore()
    rec = _Recorder(hung, probe, lambda _event: None)  # type: ignore[arg-type]
    rec.CLOSE_STALL_S = 1.0
    rec.phase(1, "acquire", at=0.0)
    rec.start()
    t0 = time.monotonic()
    with caplog.at_level("ERROR", logger="procedures.engine"):
        rec.close()
    waited = time.monotonic() - t0
    hung.release.set()
    assert 1.0 <= waited < 10.0  # the stall limit, not the store's hang
    # one batch is stuck in the commit; the rest is still queued and said so
    left = f"{2 * _Recorder.MAX_BATCH} probe samples are not stored"
    assert any(left in m for m in caplog.messages), caplog.messages
    rec.join(10)
