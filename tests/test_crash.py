"""The crash test: SIGKILL a `magbench run` at random moments, resume after each kill,
on an SQLite file and on a PostgreSQL database.

Every attitude must end up recorded exactly once (never replayed, none skipped) and every
reading stored before a kill must still be there, unchanged, after it.
"""

from __future__ import annotations

import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from procedures.store.select import is_url, open_store
from tests.store_helpers import fast_procedure_text

KILLS = 20
ROOT = Path(__file__).resolve().parents[1]


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "app.cli", *args]


def session_count(db: str) -> int:
    if is_url(db):
        import psycopg

        try:
            with psycopg.connect(db) as conn:
                row = conn.execute("SELECT COUNT(*) FROM sessions").fetchone()
        except psycopg.Error:  # not migrated yet
            return 0
        return int(row[0]) if row else 0
    if not Path(db).exists():
        return 0
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return con.execute("SELECT COUNT(*) FROM sessions").fetchone()[0]
    except sqlite3.OperationalError:
        return 0
    finally:
        con.close()


def _text(path: Path) -> str:
    return path.read_text() if path.exists() else ""


def announced_ids(events: Path) -> set[int]:
    """Reading ids the killed process announced (it announces a reading after its commit)."""
    if not events.exists():
        return set()
    out = set()
    for line in events.read_text().splitlines():
        try:
            e = json.loads(line)
        except json.JSONDecodeError:
            continue  # the line being written when the process died
        if e.get("kind") == "reading":
            out.add(int(e["id"]))
    return out


@pytest.mark.slow
def test_twenty_kills_lose_nothing_and_record_each_attitude_once(tmp_path, store_url):
    rng = random.Random(20261213)
    proc = tmp_path / "fast.toml"
    proc.write_text(fast_procedure_text(readings=30))
    db = store_url  # an SQLite file, then a PostgreSQL database
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    kept: dict[int, str] = {}
    counts: list[int] = []
    for k in range(KILLS):
        events = tmp_path / f"events-{k}.jsonl"
        if k == 0:
            args = cli("run", "--procedure", str(proc), "--unit", "SN-CRASH", "--sim",
                       "--db", str(db), "--quiet", "--events", str(events))
        else:
            args = cli("resume", "1", "--db", str(db), "--quiet", "--events", str(events))
        child = subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True)
        if k == 0:  # the first kill comes once there is a session to resume
            deadline = time.time() + 30
            while session_count(db) == 0 and time.time() < deadline:
                time.sleep(0.05)
        if k % 2:
            # half the kills at a random moment of start-up or recording ...
            time.sleep(rng.uniform(0.2, 3.5))
        else:
            # ... half at a random moment once the engine records (move, settle, acquire)
            deadline = time.time() + 30
            while '"kind": "start"' not in _text(events) and time.time() < deadline:
                time.sleep(0.02)
            time.sleep(rng.uniform(0.0, 2.0))
        child.send_signal(signal.SIGKILL)
        _, err = child.communicate(timeout=30)
        if child.returncode != -signal.SIGKILL:
            pytest.fail(f"kill {k}: the run ended by itself ({child.returncode}): {err}")
        store = open_store(db)
        now = store.readings_fingerprint(1)
        # nothing stored before this kill or any earlier one is lost or changed
        missing = [i for i in kept if i not in now]
        changed = [i for i in kept if i in now and now[i] != kept[i]]
        assert not missing and not changed, (k, len(missing), len(changed))
        # every reading the killed process announced as stored survived the kill
        assert announced_ids(events) <= set(now), k
        kept = now
        counts.append(len(now))
        store.close()
    final = subprocess.run(cli("resume", "1", "--db", str(db), "--quiet"), cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=180)
    assert final.returncode in (0, 1), final.stderr
    store = open_store(db)
    plan = store.plan(1)
    attempts = store.attempts(1)
    complete = [idx for _, idx, done in attempts if done]
    assert sorted(complete) == [p.idx for p in plan]  # each attitude exactly once
    # no attempt at an attitude after it was complete (never replayed)
    finished: set[int] = set()
    for _, idx, done in attempts:
        assert idx not in finished
        if done:
            finished.add(idx)
    # plan order kept: attitudes completed in plan order, none skipped
    assert complete == sorted(complete)
    final_ids = store.readings_fingerprint(1)
    assert all(final_ids.get(i) == h for i, h in kept.items())
    assert store.status(1) == "complete" and store.fits(1)
    interrupted = sum(1 for _, _, done in attempts if not done)
    print(f"\ncrash test: {KILLS} kills; readings in the store after each kill: {counts}; "
          f"{len(attempts)} attempts for {len(plan)} attitudes ({interrupted} cut by a kill); "
          f"final {len(final_ids)} readings")
