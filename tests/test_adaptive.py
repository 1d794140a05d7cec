"""A procedure's [stop] rule as a user meets it: `magbench run --sim` of a procedure with a
target stops early once the predicted U is met and the held-out attitudes pass, records why,
leaves a complete session that `resume` does not touch and a certificate that passes on the
held-out attitudes; a target too tight runs the whole plan and says it was not reached."""

from __future__ import annotations

import json
import re
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from procedures.adaptive import meets, targets_of
from procedures.errors import ProceduresInputError
from procedures.procedure import BUILTIN_DIR, StopRule, parse_procedure

ROOT = Path(__file__).resolve().parents[1]


def magbench(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def procedure(base: str, name: str, stop: str, readings: int = 20) -> str:
    text = (BUILTIN_DIR / f"{base}.toml").read_text()
    text = text.replace(f'name = "{base}"', f'name = "{name}"')
    text = "\n".join(f"readings = {readings}" if line.startswith("readings = ") else line
                     for line in text.splitlines())
    return text + f"\n\n[stop]\n{stop}\n"


def events(db: Path, kind: str) -> list[dict]:
    with sqlite3.connect(db) as con:
        rows = con.execute("SELECT data_json FROM events WHERE kind=? ORDER BY id", (kind,))
        return [json.loads(r[0]) for r in rows]


def plan_and_done(db: Path) -> tuple[dict[int, str], set[int]]:
    with sqlite3.connect(db) as con:
        plan = dict(con.execute("SELECT idx, role FROM plan"))
        done = {int(r[0]) for r in con.execute(
            "SELECT a.plan_idx FROM attempt_done d JOIN attempts a ON a.id = d.attempt_id")}
    return plan, done


def test_a_run_with_a_target_stops_early_and_its_certificate_passes(tmp_path):
    path = tmp_path / "adaptive-36.toml"
    path.write_text(procedure("standard-36", "adaptive-36", "target_u_az_deg = 0.05"))
    db = tmp_path / "s.sqlite"
    out = magbench("run", "--sim", "--procedure", str(path), "--unit", "SN1", "--seed", "3",
                   "--db", str(db), "--quiet")
    assert out.returncode == 0, out.stderr
    assert "stop rule: target reached: U(azimuth)" in out.stderr
    plan, done = plan_and_done(db)
    verify = {i for i, role in plan.items() if role == "verify"}
    assert verify <= done  # every held-out attitude was measured
    assert len(done) < len(plan)
    reached = events(db, "target_reached")
    assert len(reached) == 1
    assert reached[0]["u_az_deg"] <= 0.05
    assert set(reached[0]["skipped"]) == set(plan) - done  # nothing else is missing
    predicted = events(db, "uncertainty")
    # one prediction per fit attitude; none before the fewest that identify every parameter
    assert [p["after_attitudes"] for p in predicted] == list(range(1, len(predicted) + 1))
    assert all(p["u_az_deg"] is None and "not yet identifiable" in p["reason"]
               for p in predicted[:4])
    assert all(p["elapsed_s"] >= 0 for p in predicted)
    assert events(db, "stop")[-1]["status"] == "completed"

    listed = magbench("sessions", "--db", str(db))
    assert listed.returncode == 0, listed.stderr
    assert "complete" in listed.stdout and f"{len(done)}/{len(plan)}" in listed.stdout
    again = magbench("resume", "1", "--db", str(db))
    assert again.returncode == 2 and "nothing to resume" in again.stderr
    assert plan_and_done(db)[1] == done

    cert = magbench("certificate", "1", "--db", str(db), "--out", str(tmp_path / "cert"),
                    "--lab", str(ROOT / "reports" / "example-lab.toml"),
                    "--register", str(tmp_path / "register.sqlite"))
    assert cert.returncode == 0, cert.stderr
    (doc,) = (tmp_path / "cert").glob("*.json")
    v = json.loads(doc.read_text())["verification"]
    assert v["basis"] == "held-out verification attitudes"
    assert v["verdict"] == "PASS"
    assert len(v["attitudes"]) == len(verify)


def test_a_target_too_tight_runs_the_whole_plan_and_says_so(tmp_path):
    path = tmp_path / "tight-12.toml"
    path.write_text(procedure("quick-12", "tight-12", "target_u_az_deg = 0.0001", 10))
    db = tmp_path / "s.sqlite"
    out = magbench("run", "--sim", "--procedure", str(path), "--unit", "SN1", "--seed", "4",
                   "--db", str(db), "--quiet")
    assert out.returncode in (0, 1), out.stderr  # the fit's verdict; the run is complete
    assert "stop rule: the target was not reached: U(azimuth)" in out.stderr
    plan, done = plan_and_done(db)
    assert done == set(plan)
    (missed,) = events(db, "target_not_reached")
    assert missed["after_attitudes"] == sum(1 for r in plan.values() if r == "fit")
    assert missed["u_az_deg"] > 0.0001
    assert events(db, "target_reached") == []


@pytest.mark.parametrize("stop, expected", [
    ("target_u_az_deg = -0.05", "expected a positive number"),
    ("target_u_az_deg = 0", "expected a positive number"),
    ("target_u_az_deg = 30.0", "from 0 to 10"),
    ("target_u_az_deg = nan", "expected a finite number"),
    ('target_u_az_deg = "0.05"', "expected a target expanded uncertainty in degrees"),
    ("target_u_azimuth = 0.05", "target_u_azimuth"),
    ("", "expected a target"),
])
def test_a_bad_stop_rule_is_one_line_naming_the_file_and_line(tmp_path, stop, expected):
    path = tmp_path / "bad.toml"
    path.write_text(procedure("quick-12", "bad", stop))
    out = magbench("run", "--sim", "--procedure", str(path), "--unit", "SN1",
                   "--db", str(tmp_path / "s.sqlite"), timeout=60)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert re.search(r"bad\.toml:\d+: stop", lines[0]) and expected in lines[0], lines[0]
    assert not (tmp_path / "s.sqlite").exists()  # refused before anything was recorded


def test_a_stop_rule_needs_held_out_attitudes_and_room_temperature():
    text = procedure("quick-12", "no-verify", "target_u_az_deg = 0.05")
    text = text.replace('role = "verify"', 'role = "fit"')
    with pytest.raises(ProceduresInputError, match="needs held-out attitudes"):
        parse_procedure(text, "no-verify.toml")
    thermal = (BUILTIN_DIR / "thermal-4.toml").read_text() + "\n[stop]\ntarget_u_az_deg = 0.1\n"
    with pytest.raises(ProceduresInputError, match="room temperature only"):
        parse_procedure(thermal, "thermal.toml")


def test_the_rule_is_met_only_when_every_target_is():
    rule = parse_procedure(procedure("quick-12", "q", "target_u_az_deg = 0.05\n"
                                     "target_u_tf_deg = 0.02"), "q.toml").stop
    assert rule == StopRule(0.05, None, 0.02)
    targets = targets_of(rule)
    assert meets(targets, {"az": 0.04, "zen": 9.0, "tf": 0.02})
    assert not meets(targets, {"az": 0.04, "zen": 0.0, "tf": 0.03})
    assert not meets(targets, {"az": None, "zen": 0.0, "tf": 0.01})


def test_a_resumed_run_starts_its_refit_from_the_attitudes_already_recorded(tmp_path):
    # the engine and the real simulators, as tests/test_engine.py drives them: abort after
    # a few attitudes, then resume; the rule counts the first segment's attitudes too
    import threading

    from drivers.probe import Probe
    from drivers.turntable import Turntable
    from procedures import events as ev
    from procedures import simbench
    from procedures.bench import sim_bench
    from procedures.engine import Engine
    from procedures.store import SessionStore

    proc = parse_procedure(procedure("standard-36", "adaptive-36", "target_u_az_deg = 0.05",
                                     10), "adaptive-36.toml")
    bench = sim_bench()
    sim = simbench.start("SN-A1", bench, simbench.SimOptions(speed_scale=20.0), seed=2)
    tt = Turntable(sim.turntable_profile).connect()
    probe = Probe(sim.probe_profile).open()
    try:
        ident = probe.identify()
        probe.set_rate(100)
        tt.home()
        store = SessionStore(tmp_path / "s.sqlite")
        sid = store.create_session(
            operator="test", unit_serial="SN-A1", probe_model=ident.model,
            probe_serial=ident.serial, probe_firmware=ident.firmware, bench_id=bench.id,
            bench=bench.to_dict(), procedure_name=proc.name, procedure_text=proc.text,
            plan=[(a.key, a.role, *a.angles) for a in proc.attitudes], simulated=True)

        def engine(listeners):
            return Engine(store, sid, tt, probe, proc.settle, proc.acquisition,
                          bench.kinematics, listeners, stop=proc.stop)

        first = engine([])
        fired = threading.Event()

        def abort_at_seven(e):
            if isinstance(e, ev.UncertaintyPredicted) and e.after_attitudes == 7:
                fired.set()
                first.abort()

        first.add_listener(abort_at_seven)
        assert first.run().status == "aborted"
        before = len(store.done(sid))
        fit_before = sum(1 for e in store.plan(sid) if e.idx in store.done(sid)
                         and e.role == "fit")
        heard: list = []
        out = engine([heard.append]).run()
        assert out.status == "completed" and out.done < out.total
        predicted = [e for e in heard if isinstance(e, ev.UncertaintyPredicted)]
        # the second segment's first answer is the first segment's attitudes, told once
        assert fit_before >= 7 and predicted[0].after_attitudes == fit_before
        assert [e.after_attitudes for e in predicted] == list(
            range(fit_before, fit_before + len(predicted)))
        stored = [d["after_attitudes"] for _, kind, _, d in store.events(sid)
                  if kind == "uncertainty"]
        assert stored == sorted(stored)  # never replayed from 1
        assert [e for e in heard if isinstance(e, ev.TargetReached)]
        assert store.next_plan_index(sid) is None and before < len(store.done(sid))
    finally:
        probe.close()
        tt.close()
        sim.stop()
