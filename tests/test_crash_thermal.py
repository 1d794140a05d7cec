"""The issue's crash test: ten SIGKILLs at seeded random moments of a simulated thermal
`magbench run` (during soaks, moves and acquisitions), each followed by `magbench resume`:
every attitude of every plateau is recorded exactly once, every reading stored before a
kill is still there unchanged, every attitude is recorded after its plateau's soak in the
same segment, and the last resume records the rest."""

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

from procedures.procedure import load_procedure
from procedures.store import SessionStore

ROOT = Path(__file__).resolve().parents[1]
PROCEDURE = ROOT / "tests" / "data" / "thermal-crash.toml"
KILLS = 10
#: soaks at this speed: ten minutes of bench soak are six seconds (at 200x the probe's
#: 1 Hz soak stream, 200 frames a second, overruns its 115200 baud line and a command's
#: reply comes too late)
SOAK_SCALE = "100"

# what starts each phase in the event log, which occurrence of it in a segment to wait for
# (the 2nd: one attitude already recorded in that segment), and how long after it the kill
# may come (within about the phase's length at these speeds)
PHASES = {
    "soak": ("soak_start", (1,), 5.0),
    "move": ("attitude", (1, 2), 0.3),
    "acquire": ("acquire", (1, 2), 0.8),
}
# the last event before a kill says what the run was doing
DOING = {"soak_start": "soak", "soak": "soak", "attitude": "move", "moved": "settle",
         "settle": "settle", "settle_timeout": "settle", "acquire": "acquire",
         "soaked": "between", "soak_timeout": "between", "recorded": "between"}


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "app.cli", *args]


def logged(path: Path) -> list[dict]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break  # the line being written when the process died
    return out


def wait_for(child: subprocess.Popen[str], path: Path, kind: str, nth: int,
             timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sum(e.get("kind") == kind for e in logged(path)) >= nth:
            return
        if child.poll() is not None:
            pytest.fail(f"{path.name}: the run ended ({child.returncode}) before {kind} "
                        f"#{nth}: {child.communicate()[1]}")
        time.sleep(0.01)
    pytest.fail(f"{path.name}: {kind} #{nth} never came")


def doing(events: list[dict]) -> str:
    for e in reversed(events):
        if e.get("kind") in DOING:
            return DOING[e["kind"]]
    return "starting"


def check_soaked_before_recording(events: list[dict], plateau_of: dict[int, int | None],
                                  name: str) -> None:
    """In one run segment, each attitude is recorded after its plateau's soak ended."""
    soaked: int | None = None
    for e in events:
        if e.get("kind") == "soak_start":
            soaked = None
        elif e.get("kind") in ("soaked", "soak_timeout"):
            soaked = e["plateau"]
        elif e.get("kind") == "recorded":
            assert soaked is not None and plateau_of[e["idx"]] == soaked, (name, e)


@pytest.mark.slow
def test_ten_random_kills_of_a_thermal_run_each_resumed_record_each_attitude_once(tmp_path):
    t_start = time.monotonic()
    rng = random.Random(20261216)
    plan_phases = rng.sample(["soak"] * 4 + ["move"] * 3 + ["acquire"] * 3, KILLS)
    db = tmp_path / "crash.sqlite"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    kept: dict[int, str] = {}
    landed: list[str] = []
    logs: list[Path] = []
    for k, phase in enumerate(plan_phases):
        kind, nths, delay = PHASES[phase]
        log = tmp_path / f"events-{k}.jsonl"
        logs.append(log)
        if k == 0:
            args = cli("run", "--procedure", str(PROCEDURE), "--unit", "SN-TKILL", "--sim",
                       "--soak-time-scale", SOAK_SCALE, "--db", str(db), "--quiet",
                       "--events", str(log))
        else:
            args = cli("resume", "1", "--db", str(db), "--quiet", "--events", str(log))
        child = subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True)
        try:
            wait_for(child, log, kind, rng.choice(nths))
            time.sleep(rng.uniform(0.0, delay))
        finally:
            child.send_signal(signal.SIGKILL)
        _, err = child.communicate(timeout=30)
        assert child.returncode == -signal.SIGKILL, f"kill {k}: ended by itself: {err}"
        landed.append(doing(logged(log)))
        store = SessionStore(db)
        now = store.readings_fingerprint(1)
        lost = [i for i, h in kept.items() if now.get(i) != h]
        assert not lost, f"kill {k}: readings lost or changed: {lost[:5]}"
        kept = now
        store.close()
    log = tmp_path / "events-final.jsonl"
    logs.append(log)
    final = subprocess.run(cli("resume", "1", "--db", str(db), "--quiet", "--events", str(log)),
                           cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    # recorded in full; the small procedure's fit may pass, fail or be refused (said so)
    assert final.returncode in (0, 1) or "recorded but not fitted" in final.stdout, (
        final.stdout, final.stderr)
    assert "Traceback" not in final.stderr, final.stderr

    store = SessionStore(db)
    plan = store.plan(1)
    expected = {i.key for i in load_procedure(PROCEDURE).plan_items()}
    assert {e.key for e in plan} == expected and len(plan) == len(expected)
    attempts = store.attempts(1)
    complete = [idx for _, idx, done in attempts if done]
    assert sorted(complete) == sorted(e.idx for e in plan)  # each (plateau, attitude) once
    finished: set[int] = set()
    for _, idx, done in attempts:
        assert idx not in finished  # never tried again after it was complete
        if done:
            finished.add(idx)
    now = store.readings_fingerprint(1)
    assert all(now.get(i) == h for i, h in kept.items())
    assert store.next_plan_index(1) is None
    stops = [d for _, kind, _, d in store.events(1) if kind == "stop"]
    assert stops and stops[-1]["status"] == "completed", stops
    plateau_of = {e.idx: e.plateau for e in plan}
    for path in logs:
        check_soaked_before_recording(logged(path), plateau_of, path.name)
    soaks = sum(kind == "soak_start" for _, kind, _, _ in store.events(1))
    assert soaks >= KILLS + 1  # every resumed segment soaked its plateau again
    print(f"\nthermal crash test: {KILLS} kills (planned {plan_phases}, landed in {landed}), "
          f"{len(plan)} entries over {len({e.plateau for e in plan})} plateaus, "
          f"{len(attempts)} attempts, {soaks} soaks, {len(now)} readings kept; "
          f"{time.monotonic() - t_start:.1f} s wall")
