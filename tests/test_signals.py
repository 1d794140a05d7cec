"""Ctrl-C (SIGINT) and SIGTERM during `magbench run` / `magbench resume`, as a technician
meets them: the CLI in a subprocess against a `magbench sim` process started separately,
so that after the CLI has exited the simulated table can still be asked (over Modbus)
whether it is moving, and the store whether the session is resumable with its readings."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sim_process import (
    Sim,
    bench_file,
    events,
    interrupt,
    magbench_sim,
    start,
    table,
    wait_mid_move,
)

from procedures.store import SessionStore

ROOT = Path(__file__).resolve().parents[1]
UNIT = "SIM0001"  # the serial `magbench sim`'s probe reports


@pytest.fixture
def sim() -> Iterator[Sim]:
    with magbench_sim() as s:
        yield s


def assert_stopped_short(sim: Sim, commanded: list[float]) -> None:
    """The table is at rest and did not finish the interrupted move."""
    with table(sim) as t:
        a = t.status()
        time.sleep(0.3)
        b = t.status()
    assert not a.moving and not b.moving
    assert a.attitude.as_tuple() == pytest.approx(b.attitude.as_tuple(), abs=1e-6)
    err = max(abs((x - y + 180.0) % 360.0 - 180.0)
              for x, y in zip(b.attitude.as_tuple(), commanded, strict=True))
    assert err > 1.0, "the table finished the move instead of stopping"


def assert_resumable(db: Path, sid: int, log: Path) -> None:
    store = SessionStore(db, create=False)
    try:
        assert store.status(sid) == "aborted"
        stored = sum(e["kind"] == "reading" for e in events(log))
        assert stored > 0
        assert store.count_readings(sid) == stored  # every reading taken was kept
        assert store.next_plan_index(sid) is not None
    finally:
        store.close()


@pytest.mark.parametrize("sigs", [(signal.SIGINT,), (signal.SIGTERM,),
                                  (signal.SIGINT, signal.SIGINT)],
                         ids=["sigint", "sigterm", "sigint-twice"])
def test_a_signal_mid_move_stops_the_table_keeps_the_data_and_says_how_to_resume(
        tmp_path, sim, sigs):
    bench = bench_file(tmp_path, sim.port, sim.probe)
    db, log = tmp_path / "s.sqlite", tmp_path / "ev.jsonl"
    proc = start(["run", "--procedure", "quick-12", "--unit", UNIT, "--bench", str(bench),
                  "--db", str(db), "--events", str(log), "--quiet"])
    moving_to = wait_mid_move(proc, log, 0)
    out, err = interrupt(proc, *sigs)
    assert "Traceback" not in err, err
    assert proc.returncode == 2, (out, err)
    sid = next(e["id"] for e in events(log) if e["kind"] == "session")
    assert f"magbench resume {sid}" in out, out
    assert_stopped_short(sim, moving_to["commanded"])
    assert_resumable(db, sid, log)


def test_resume_interrupted_by_sigterm_then_resumed_to_the_end(tmp_path, sim):
    bench = bench_file(tmp_path, sim.port, sim.probe)
    db, log = tmp_path / "s.sqlite", tmp_path / "ev.jsonl"
    proc = start(["run", "--procedure", "quick-12", "--unit", UNIT, "--bench", str(bench),
                  "--db", str(db), "--events", str(log), "--quiet"])
    wait_mid_move(proc, log, 0)
    interrupt(proc, signal.SIGINT)
    assert proc.returncode == 2
    sid = next(e["id"] for e in events(log) if e["kind"] == "session")
    n_rec = sum(e["kind"] == "recorded" for e in events(log))

    proc = start(["resume", str(sid), "--db", str(db), "--events", str(log), "--quiet"])
    moving_to = wait_mid_move(proc, log, n_rec)
    out, err = interrupt(proc, signal.SIGTERM)
    assert "Traceback" not in err, err
    assert proc.returncode == 2, (out, err)
    assert f"magbench resume {sid}" in out, out
    assert_stopped_short(sim, moving_to["commanded"])
    assert_resumable(db, sid, log)

    done = subprocess.run([sys.executable, "-m", "app.cli", "resume", str(sid), "--db",
                           str(db), "--quiet"], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode in (0, 1), done.stdout + done.stderr
    store = SessionStore(db, create=False)
    try:
        assert store.status(sid) == "complete"
    finally:
        store.close()
