"""SIGKILL a simulated thermal `magbench run` during its soaks and mid-plateau, resume after
each kill: every attitude of every plateau recorded exactly once, every stored reading kept,
an interrupted plateau soaked again."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from procedures.store import SessionStore
from tests.thermal_helpers import thermal_procedure_text

ROOT = Path(__file__).resolve().parents[1]


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "app.cli", *args]


def logged(events: Path) -> list[dict]:
    if not events.exists():
        return []
    out = []
    for line in events.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # the line being written when the process died
    return out


def wait_for(events: Path, match, timeout: float = 120.0) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if any(match(e) for e in logged(events)):
            return
        time.sleep(0.02)
    pytest.fail(f"{events.name}: the awaited event never came")


# (what to wait for, then a random delay): during the first soak, during the second, and
# mid-plateau (after an attitude of the second plateau is recorded)
KILLS = [
    (lambda e: e.get("kind") == "soak_start" and e.get("plateau") == 0, 1.0),
    (lambda e: e.get("kind") == "soak_start" and e.get("plateau") == 1, 1.0),
    (lambda e: e.get("kind") == "recorded" and str(e.get("key", "")).startswith("T27."),
     0.3),
]


@pytest.mark.slow
def test_kills_mid_soak_and_mid_plateau_record_each_attitude_of_each_plateau_once(tmp_path):
    rng = random.Random(20261216)
    proc = tmp_path / "thermal.toml"
    proc.write_text(thermal_procedure_text())
    db = tmp_path / "crash.sqlite"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    kept: dict[int, str] = {}
    for k, (match, delay) in enumerate(KILLS):
        events = tmp_path / f"events-{k}.jsonl"
        if k == 0:
            args = cli("run", "--procedure", str(proc), "--unit", "SN-TCRASH", "--sim",
                       "--soak-time-scale", "100", "--db", str(db), "--quiet",
                       "--events", str(events))
        else:
            args = cli("resume", "1", "--db", str(db), "--quiet", "--events", str(events))
        child = subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True)
        try:
            wait_for(events, match)
            time.sleep(rng.uniform(0.0, delay))
        finally:
            child.send_signal(signal.SIGKILL)
        _, err = child.communicate(timeout=30)
        assert child.returncode == -signal.SIGKILL, f"kill {k}: ended by itself: {err}"
        store = SessionStore(db)
        now = store.readings_fingerprint(1)
        assert all(now.get(i) == h for i, h in kept.items()), k  # nothing lost or changed
        kept = now
        store.close()
    final = subprocess.run(cli("resume", "1", "--db", str(db), "--quiet"), cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=300)
    # the small procedure is not meant to be fitted: recorded in full, the fit may refuse
    assert final.returncode in (0, 1) or "recorded but not fitted" in final.stdout, (
        final.stdout, final.stderr)
    store = SessionStore(db)
    plan = store.plan(1)
    assert {e.plateau for e in plan} == {0, 1}
    attempts = store.attempts(1)
    complete = [idx for _, idx, done in attempts if done]
    assert sorted(complete) == [p.idx for p in plan]  # each (plateau, attitude) once
    finished: set[int] = set()
    for _, idx, done in attempts:
        assert idx not in finished  # never replayed after it was complete
        if done:
            finished.add(idx)
    assert all(store.readings_fingerprint(1).get(i) == h for i, h in kept.items())
    soaks = [d["key"] for _, kind, _, d in store.events(1) if kind == "soak_start"]
    # T24 soaked, killed, soaked again; T27 soaked, killed, again, killed mid-plateau, again
    assert soaks == ["T24", "T24", "T27", "T27", "T27"], soaks
    assert store.next_plan_index(1) is None
