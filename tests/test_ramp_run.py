"""Acquisition while the chamber ramps, on the simulated bench through the CLI (issue 13):
a run of tests/data/ramp-short.toml records visit after visit of its ramp attitudes at
rising temperatures, each an ordinary fit attempt; a run stopped mid-ramp (SIGTERM, then
SIGKILL) resumes without a soak, keeps every reading and finishes the ramp once."""

from __future__ import annotations

import collections
import os
import signal
import subprocess
from pathlib import Path

import pytest

from procedures.procedure import RAMP_KEY, load_procedure
from procedures.store import SessionStore
from tests.test_crash_thermal import cli, logged, wait_for

ROOT = Path(__file__).resolve().parents[1]
PROCEDURE = ROOT / "tests" / "data" / "ramp-short.toml"
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def run_args(db: Path, log: Path, unit: str) -> list[str]:
    return cli("run", "--procedure", str(PROCEDURE), "--unit", unit, "--sim", "--db", str(db),
               "--quiet", "--events", str(log))


def visits(store: SessionStore, sid: int = 1) -> list[tuple[str, list[float], list[float]]]:
    """Each complete attempt at a ramp entry: (plan key, host times, temperatures) of its
    acquisition readings, in the order recorded."""
    raw = store.raw_data(sid)
    plan = {p.idx: p for p in raw.plan}
    ramp = {q.idx for q in raw.plateaus if q.key == RAMP_KEY}
    readings = collections.defaultdict(list)
    for r in raw.readings:
        readings[r.attempt_id].append(r)
    out = []
    for a in raw.attempts:
        if a.n_readings is None or plan[a.plan_idx].plateau not in ramp:
            continue
        assert a.first_reading_id is not None and a.last_reading_id is not None
        rows = [r for r in readings[a.attempt_id] if r.phase == "acquire"
                and a.first_reading_id <= r.id <= a.last_reading_id]
        assert len(rows) == a.n_readings
        out.append((plan[a.plan_idx].key, [r.reading.host_time for r in rows],
                    [r.reading.temp_c for r in rows]))
    return out


def kinds(store: SessionStore, sid: int = 1) -> list[tuple[str, dict]]:
    return [(kind, data) for _, kind, _, data in store.events(sid)]


def test_a_ramp_run_records_visits_at_rising_temperatures_as_fit_attempts(tmp_path):
    db, log = tmp_path / "ramp.sqlite", tmp_path / "events.jsonl"
    out = subprocess.run(run_args(db, log, "SN-RAMP1"), cwd=ROOT, env=ENV, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode in (0, 1), (out.stdout, out.stderr)  # finished and fitted
    assert "Traceback" not in out.stderr
    store = SessionStore(db)
    assert store.status(1) == "complete"
    proc = load_procedure(PROCEDURE)
    assert proc.ramp is not None
    v = visits(store)
    per = collections.Counter(key for key, _, _ in v)
    # every ramp attitude visited several times, each visit the ramp's readings
    assert set(per) == {f"{RAMP_KEY}.{k}" for k in proc.ramp.attitudes}
    assert min(per.values()) >= 3, per
    assert all(len(t) == proc.ramp.readings for _, t, _ in v)
    # in time order, at the probe's rising temperature over most of the ramp's span
    times = [t for _, ts, _ in v for t in ts]
    assert times == sorted(times)
    temps = [c for _, _, cs in v for c in cs]
    span = proc.ramp.to_c - proc.ramp.from_c
    assert min(temps) <= proc.ramp.from_c + 1.0
    assert max(temps) - min(temps) >= 0.7 * span, (min(temps), max(temps))
    third = len(temps) // 3
    assert sum(temps[-third:]) / third > sum(temps[:third]) / third + 0.3 * span
    # the plan entries are ordinary fit entries; the held-out plateau ran once, after it
    plan = store.plan(1)
    assert {e.role for e in plan if e.key.startswith(f"{RAMP_KEY}.")} == {"fit"}
    done = store.done(1)
    assert len(done) == len(plan)
    # the fit gets every visit, not each entry's first: the readings the analysis reads
    acquired = [(e.key, len(rows)) for e, _, rows in store.acquisition(1)
                if e.key.startswith(f"{RAMP_KEY}.")]
    assert sorted(acquired) == sorted((key, len(t)) for key, t, _ in v)
    # and fits them with the channel's lag (the run's summary line)
    assert "temperature channel lag:" in out.stdout, out.stdout
    ev = kinds(store)
    names = [k for k, _ in ev]
    assert names.count("ramp_start") == 1 and names.count("ramp_done") == 1
    assert [d["stage"] for k, d in ev if k == "ramp_stage"] == ["hold"]
    first_t36 = next(i for i, (k, d) in enumerate(ev) if k == "soak_start" and d["key"] == "T36")
    assert names.index("ramp_done") < first_t36
    ramp_done = next(d for k, d in ev if k == "ramp_done")
    assert ramp_done["visits"] == len(v)
    # listeners heard the same: a visit is a `recorded` event between start and done
    events = logged(log)
    start = next(i for i, e in enumerate(events) if e["kind"] == "ramp_start")
    end = next(i for i, e in enumerate(events) if e["kind"] == "ramp_done")
    assert sum(e["kind"] == "recorded" for e in events[start:end]) == len(v)


def interrupt(args: list[str], log: Path, after_visits: int, sig: int) -> int:
    """Start `args`, send `sig` once `after_visits` ramp visits were recorded in this
    segment; the exit code."""
    child = subprocess.Popen(args, cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        wait_for(child, log, "ramp_start", 1)
        n = sum(e["kind"] == "recorded" for e in logged(log)) + after_visits
        wait_for(child, log, "recorded", n)
    finally:
        child.send_signal(sig)
    out, err = child.communicate(timeout=60)
    assert "Traceback" not in err, err
    if sig == signal.SIGTERM:
        assert child.returncode == 2, (out, err)
        assert "resume with: magbench resume 1" in out, out
    return child.returncode


@pytest.mark.slow
def test_a_run_stopped_mid_ramp_resumes_the_ramp_and_keeps_every_reading(tmp_path):
    db = tmp_path / "ramp.sqlite"
    logs = [tmp_path / f"events-{k}.jsonl" for k in range(3)]
    # SIGTERM mid-ramp: the abort path (table stopped, heater safe, data kept)
    interrupt(run_args(db, logs[0], "SN-RAMP2"), logs[0], 12, signal.SIGTERM)
    store = SessionStore(db)
    assert store.status(1) == "aborted"
    assert store.next_plan_index(1) == 0  # the ramp's entries are not finished
    before = store.readings_fingerprint(1)
    n_visits = len(visits(store))
    assert n_visits >= 12
    store.close()
    # SIGKILL of the resumed run mid-ramp
    assert interrupt(cli("resume", "1", "--db", str(db), "--quiet", "--events", str(logs[1])),
                     logs[1], 6, signal.SIGKILL) == -signal.SIGKILL
    store = SessionStore(db)
    assert store.status(1) == "interrupted"
    middle = store.readings_fingerprint(1)
    assert all(middle.get(i) == h for i, h in before.items())
    assert len(middle) > len(before)
    store.close()
    final = subprocess.run(cli("resume", "1", "--db", str(db), "--quiet", "--events",
                               str(logs[2])), cwd=ROOT, env=ENV, capture_output=True,
                           text=True, timeout=300)
    assert final.returncode in (0, 1), (final.stdout, final.stderr)
    store = SessionStore(db)
    assert store.status(1) == "complete"
    after = store.readings_fingerprint(1)
    assert all(after.get(i) == h for i, h in middle.items())  # no reading lost or changed
    assert len(after) > len(middle)
    assert len(visits(store)) > n_visits
    ev = kinds(store)
    starts = [d for k, d in ev if k == "ramp_start"]
    assert [d["resumed"] for d in starts] == [False, True, True]
    assert [k for k, _ in ev].count("ramp_done") == 1
    # the resumed segments did not soak the ramp's plateau again; the held-out plateau was
    # soaked and recorded once, after the ramp was done
    assert [d["key"] for k, d in ev if k == "soak_start"] == [RAMP_KEY, "T36"]
    plan = {e.idx: e for e in store.plan(1)}
    t36 = [idx for _, idx, ok in store.attempts(1) if ok and plan[idx].key.startswith("T36.")]
    assert sorted(t36) == sorted(i for i, e in plan.items() if e.key.startswith("T36."))
    for path in logs[1:]:
        first = logged(path)
        assert not any(e["kind"] == "soak_start" and e["key"] == RAMP_KEY for e in first)
